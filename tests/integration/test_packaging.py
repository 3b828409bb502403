"""The wheel carries its package data: migrations, default configs, the world set and the URDF templates,
and an installed (non-editable) copy finds them through importlib.resources."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    cmd = [sys.executable, "-c",
           "import sys, setuptools.build_meta as b; print(b.build_wheel(sys.argv[1]))", str(out)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return out / done.stdout.strip().splitlines()[-1]


def test_wheel_holds_package_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ("cbfsac_cli/resources/configs/default.toml", "cbfsac_cli/resources/configs/robots/spot.toml",
                   "cbfsac_cli/resources/migrations/env.py", "cbfsac_cli/resources/migrations/script.py.mako",
                   "cbfsac_cli/resources/migrations/versions/0001_initial.py",
                   "cbfsac_cli/resources/worlds/worlds.npz", "cbfsac_cli/resources/worlds/manifest.json"):
        assert needed in names, needed
    assert any(n.startswith("cbfsac_cli/sim/assets/") and n.endswith(".template") for n in names)


def test_installed_wheel_resolves_resources(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "site"
    with zipfile.ZipFile(wheel) as archive:
        archive.extractall(target)  # a wheel is a zip laid out as site-packages
    probe = (
        "import sys; sys.path.insert(0, sys.argv[1]);"
        "import cbfsac_cli.config as c, cbfsac_cli.store.schema as s, cbfsac_cli.worldset as w;"
        "assert sys.argv[1] in str(c.default_config_path()), c.default_config_path();"
        "assert sys.argv[1] in str(s.migrations_dir()), s.migrations_dir();"
        "assert len(w.load_project_worlds()) == 300; print('ok')"
    )
    done = subprocess.run([sys.executable, "-c", probe, str(target)], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]
