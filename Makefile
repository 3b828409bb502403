# Two commands on a fresh machine: `make demo` and `make test` (each creates .venv when missing).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/pip
# torch is pinned to the CPU wheel through constraints.txt; edit it (or install torch yourself) for another build.
# TORCH_INDEX: PyTorch's CPU wheel index, for a machine that installs from the public index, where the pin alone
# resolves the CUDA build and ~17 nvidia packages: make test TORCH_INDEX=https://download.pytorch.org/whl/cpu
# (an extra index: the other packages still come from pip's own, and 2.13.0+cpu outranks 2.13.0 for the pin).
# Empty by default: pip uses only its configured index, as on machines that install offline.
TORCH_INDEX ?=
PIP_INSTALL := $(PIP) install --disable-pip-version-check -c constraints.txt$(if $(TORCH_INDEX), --extra-index-url $(TORCH_INDEX))
DEMO_DIR ?= demo-out

.PHONY: install demo test test-fast lint bench bench-pendulum results clean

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

# The unit and CLI tests alone (no episodes of the integration and end-to-end suites): a minute or so.
test-fast: install
	$(BIN)/pytest -q tests/unit tests/cli

lint: install
	$(BIN)/ruff check cbfsac_cli tests bench scripts migrations
	$(BIN)/lint-imports --no-cache

# Every performance script (a few minutes); the Pendulum learning check (~10 min) has its own target.
bench: install
	@for f in bench/*.py; do [ "$$f" = bench/pendulum.py ] && continue; echo "== $$f"; $(BIN)/python $$f || exit 1; done

bench-pendulum: install
	$(BIN)/python bench/pendulum.py

# Re-make docs/results.md's headline (Table I and the two sweeps on each family's test worlds) into a fresh store:
# hours on 2 cores (scripts/headline_results.py says how many); RESULTS_DB names the store.
RESULTS_DB ?= sqlite:///results.db
results: install
	$(BIN)/python scripts/headline_results.py --db $(RESULTS_DB)

clean:
	rm -rf $(VENV) $(DEMO_DIR) build *.egg-info
