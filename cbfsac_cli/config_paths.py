"""Where the shipped config files lie, without the typed config (pydantic): `cbfsac --help` names the robot
profiles at import time and must not pay for validation it never does. `cbfsac_cli.config` re-exports these."""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def _configs_dir() -> Path:
    """The shipped configs/ directory (package data in a wheel, the checkout's configs/ in development)."""
    try:
        path = Path(str(resources.files("cbfsac_cli.resources.configs")))
        if (path / "default.toml").is_file():
            return path
    except ModuleNotFoundError:
        pass
    return Path(__file__).resolve().parents[1] / "configs"


def default_config_path() -> Path:
    return _configs_dir() / "default.toml"


def robot_overlay_path(robot: str) -> Path | None:
    """configs/robots/<robot>.toml, or None for the default profile."""
    path = _configs_dir() / "robots" / f"{robot}.toml"
    return path if path.is_file() else None


def available_robots() -> list[str]:
    names = {p.stem for p in (_configs_dir() / "robots").glob("*.toml")}
    return sorted(names | {"jackal"})
