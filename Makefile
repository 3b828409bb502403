# Two commands on a fresh machine: `make demo` and `make test` (each creates .venv when missing).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/pip
# torch is pinned to the CPU wheel through constraints.txt; edit it (or install torch yourself) for another build.
PIP_INSTALL := $(PIP) install --disable-pip-version-check -c constraints.txt
DEMO_DIR ?= demo-out

.PHONY: install demo test lint bench bench-pendulum clean

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: $(BIN)/activate pyproject.toml constraints.txt
	$(PIP_INSTALL) -e '.[dev]'
	touch $@

install: $(VENV)/.installed

demo: install
	bash scripts/demo.sh $(DEMO_DIR)

test: install
	$(BIN)/pytest -q

lint: install
	$(BIN)/ruff check cbfsac_cli tests bench scripts migrations

# Every performance script (a few minutes); the Pendulum learning check (~10 min) has its own target.
bench: install
	@for f in bench/*.py; do [ "$$f" = bench/pendulum.py ] && continue; echo "== $$f"; $(BIN)/python $$f || exit 1; done

bench-pendulum: install
	$(BIN)/python bench/pendulum.py

clean:
	rm -rf $(VENV) $(DEMO_DIR) build *.egg-info
