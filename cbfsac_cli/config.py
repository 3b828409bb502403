"""Resolving the typed configuration: default.toml <- robot overlay (`--robot`) <- `--config FILE`... <-
`--set key.path=value`..., validated into a Config; any error names the key, the file (or `--set`) and what was
expected.

The defaults live in ONE place, `configs/default.toml` (shipped with the package); its comments give each value's
unit and source. The section models (types, units, admissible ranges) are in cbfsac_cli.config_sections and
importable from here, as are the file locations of cbfsac_cli.config_paths.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

# The file locations live in a module without pydantic (the CLI's help reads them); re-exported here.
from cbfsac_cli.config_paths import available_robots, default_config_path, robot_overlay_path
from cbfsac_cli.config_sections import (
    DWA,
    MPC,
    PD,
    SAC,
    ZCBF,
    Config,
    ControllerZcbf,
    Episode,
    Filter,
    MapCfg,
    Planner,
    PlannerProfile,
    Rates,
    Reward,
    Robot,
    Sensor,
    Train,
    Unstick,
)
from cbfsac_cli.errors import ConfigError

__all__ = [
    "DWA", "MPC", "PD", "SAC", "ZCBF", "ControllerZcbf", "Config", "Episode", "Filter", "MapCfg", "Planner",
    "PlannerProfile", "Rates", "Reward", "Robot", "Sensor", "Train", "Unstick",
    "available_robots", "config_origins", "default_config_path", "default_value", "load_config", "parse_set",
    "robot_overlay_path",
]


@dataclass(frozen=True)
class _Layer:
    label: str  # what a user recognises: a file path or "--set"
    data: dict[str, Any]


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"config file {path} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc.strerror}") from None


def parse_set(expr: str) -> dict[str, Any]:
    """`key.path=value` -> nested dict; the value is read as TOML (1.5, true, [1, 2], "s"), else as a string."""
    key, sep, raw = expr.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise ConfigError(f"--set {expr!r}: expected key.path=value, e.g. --set sac.lr=1e-4")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # bare words are strings: --set robot.name=spot
    nested: dict[str, Any] = {}
    node = nested
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return nested


def _merge(base: dict[str, Any], over: dict[str, Any], origin: dict[tuple[str, ...], str], label: str,
           prefix: tuple[str, ...] = ()) -> None:
    """Deep-merge `over` into `base`, recording which layer set each leaf; unknown keys are errors."""
    for key, value in over.items():
        path = (*prefix, key)
        dotted = ".".join(path)
        if key not in base:
            raise ConfigError(f"{label}: unknown key '{dotted}'" + _suggest(key, base))
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ConfigError(f"{label}: '{dotted}' is a section; expected a table of keys, got {value!r}")
            _merge(base[key], value, origin, label, path)
        else:
            if isinstance(value, dict):
                raise ConfigError(f"{label}: '{dotted}' is a value, not a section")
            base[key] = value
            origin[path] = label


def _suggest(key: str, section: dict[str, Any]) -> str:
    import difflib

    close = difflib.get_close_matches(key, list(section), n=1)
    return f" (did you mean '{close[0]}'?)" if close else f" (known: {', '.join(sorted(section))})"


def _leaf_origins(data: dict[str, Any], label: str, prefix: tuple[str, ...] = ()) -> dict[tuple[str, ...], str]:
    out: dict[tuple[str, ...], str] = {}
    for key, value in data.items():
        path = (*prefix, key)
        if isinstance(value, dict):
            out.update(_leaf_origins(value, label, path))
        out[path] = label
    return out


def _explain(exc: ValidationError, origin: dict[tuple[str, ...], str], order: list[str]) -> str:
    """One line: which layer, which key, what was expected."""
    err = exc.errors()[0]
    loc = tuple(str(p) for p in err["loc"] if not isinstance(p, int))
    dotted = ".".join(loc) or "config"
    # A leaf error has its own origin; a section-level (cross-field) error blames the latest layer under it.
    under = [origin[p] for p in origin if p[: len(loc)] == loc and len(p) > len(loc)]
    label = origin.get(loc) if not under else max(under, key=order.index)
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "missing":
        return f"{label}: '{dotted}' is missing"
    given = err.get("input")
    shown = "" if isinstance(given, dict) else f" (got {given!r})"
    key = "" if not loc else f"'{dotted}': "
    return f"{label}: {key}{msg}{shown}"


def load_config(files: list[Path] | None = None, overrides: list[str] | None = None,
                robot: str | None = None) -> Config:
    """Resolve default.toml <- robot overlay <- files <- overrides into a validated Config."""
    merged, origin, order = _resolve(files, overrides, robot)
    try:
        return Config.model_validate(merged)
    except ValidationError as exc:
        raise ConfigError(_explain(exc, origin, order)) from None


def config_origins(files: list[Path] | None = None, overrides: list[str] | None = None,
                   robot: str | None = None) -> dict[str, str]:
    """Dotted key -> the layer its resolved value came from: default.toml's path, an overlay file's path or
    "--set key=value" (what `cbfsac config show` names as a value's source)."""
    _, origin, _ = _resolve(files, overrides, robot)
    return {".".join(path): label for path, label in origin.items()}


def default_value(dotted: str) -> Any:
    """The value default.toml gives the dotted key `dotted` (e.g. "robot.r_v"), as written there (unvalidated):
    the default for a reader of a stored run whose config lacks the key. KeyError when default.toml has none."""
    node: Any = _read_toml(default_config_path())
    for part in dotted.split("."):
        node = node[part]
    return node


def _overlay_path(file: Path | str) -> Path:
    """--config FILE as given, or a shipped overlay by name (`--config paper` = configs/paper.toml) where no such
    file exists, so an installed cbfsac reaches the overlays it carries."""
    path = Path(file)
    shipped = default_config_path().parent / f"{path.name}.toml"
    if not path.exists() and path.suffix == "" and path.parent == Path(".") and shipped.is_file():
        return shipped
    return path


def _resolve(files: list[Path] | None, overrides: list[str] | None,
             robot: str | None) -> tuple[dict[str, Any], dict[tuple[str, ...], str], list[str]]:
    """The merged layers (unvalidated), which layer set each key, and the layers' labels in order."""
    default_path = default_config_path()
    merged = _read_toml(default_path)
    origin = _leaf_origins(merged, str(default_path))
    layers: list[_Layer] = []
    if robot is not None and robot != "jackal":
        overlay = robot_overlay_path(robot)
        if overlay is None:
            raise ConfigError(f"--robot {robot!r}: unknown robot profile (known: {', '.join(available_robots())})")
        layers.append(_Layer(str(overlay), _read_toml(overlay)))
    layers += [_Layer(str(path), _read_toml(path)) for path in map(_overlay_path, files or [])]
    layers += [_Layer(f"--set {expr}", parse_set(expr)) for expr in overrides or []]
    for layer in layers:
        _merge(merged, layer.data, origin, layer.label)
    return merged, origin, [str(default_path)] + [layer.label for layer in layers]
