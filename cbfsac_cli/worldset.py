"""World sets at the I/O edge: the project's own set (package data), BARN directories, world specs.

The project's set "own" lives in `worlds/worlds.npz` + `worlds/manifest.json` (written by
scripts/generate_worlds.py), installed as package `cbfsac_cli.resources.worlds`; from a checkout it is read
from the repository's `worlds/` directory. Its 300 worlds have a fixed split: train (40), val (50), test (50).

The project's worlds come in two families, each a set name no store is needed for:
  `static` (alias `own`): the worlds as generated; their set name is "own" (world keys `own:12`);
  `dynamic`: the same grids, set name "dynamic" (world keys `dynamic:12`) and World.family "dynamic": the
  episode adds moving obstacles. Both share the split. Every other set (imported BARN ...) is static.

A world spec names worlds everywhere in the tool: `SET:SELECTOR` or a bare `SELECTOR` (the static family),
SELECTOR = `train` | `val` | `test` | `all` | a list of ids and inclusive ranges such as `3,7,12`, `0-49`,
`1-3,9`. Examples: `test`, `own:0-49`, `static:train`, `dynamic:val`, `dynamic:3,7`, `barn:all`.
A bare set name (`barn`, `dynamic`) means that whole set (`barn:all`).
"""

from __future__ import annotations

import difflib
import io
import json
import re
from collections.abc import Mapping, Sequence
from importlib import resources
from importlib.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np

from cbfsac_cli.errors import CbfsacError, UsageError
from cbfsac_cli.geometry.generator import configuration_space
from cbfsac_cli.geometry.world import METRIC_NAMES, World

#: Name of the project's own world set: the set name its static worlds carry (world keys `own:12`).
OWN_SET: str = "own"
#: The project's worlds by family: `static` is `own`; `dynamic` the same grids with moving obstacles.
STATIC_SET: str = "static"
DYNAMIC_SET: str = "dynamic"
#: Set names of the project's own worlds (no store needed) -> their family.
PROJECT_SETS: dict[str, str] = {OWN_SET: "static", STATIC_SET: "static", DYNAMIC_SET: "dynamic"}
#: Family -> the set name its worlds carry.
_FAMILY_SET: dict[str, str] = {"static": OWN_SET, "dynamic": DYNAMIC_SET}
#: Named selectors every spec understands.
SPLIT_NAMES: tuple[str, ...] = ("train", "val", "test")
ALL: str = "all"
WORLDS_FILE: str = "worlds.npz"
MANIFEST_FILE: str = "manifest.json"
_RESOURCE_PACKAGE: str = "cbfsac_cli.resources.worlds"
#: BARN grids are 30 x 30 cells.
BARN_SHAPE: tuple[int, int] = (30, 30)
#: Most problems listed in one error message.
_MAX_LISTED: int = 10

_SELECTORS = ", ".join((*SPLIT_NAMES, ALL))
_SPEC_FORMS = (f"expected {', '.join(f'SET:{name}' for name in (*SPLIT_NAMES, ALL))}, SET:3,7,12, SET:0-49 or "
               "SET:1-3,9 (SET: may be left out)")
_SET_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*\Z")
_ID_ITEM = re.compile(r"(\d+)(?:-(\d+))?\Z")


# ---------------------------------------------------------------------------------------------- world specs
def parse_world_spec(spec: str, default_set: str = OWN_SET) -> tuple[str, str | list[int]]:
    """`SET:SELECTOR` or `SELECTOR` -> (set name as given, a split name | "all" | ids in the order given, no
    repeats).

    Raises UsageError naming the spec and the expected forms (and the selector meant, for a typo like `vall`).
    """
    text = spec.strip()
    set_name, sep, selector = text.partition(":")
    if not sep:
        set_name, selector = _bare(spec, text, default_set)
    set_name, selector = set_name.strip(), selector.strip()
    if not _SET_NAME.match(set_name):
        raise UsageError(f"bad world spec {spec!r}: bad set name {set_name!r}; {_SPEC_FORMS}")
    if selector in (*SPLIT_NAMES, ALL):
        return set_name, selector
    if _SET_NAME.match(selector):
        raise _unknown_selector(spec, selector)
    return set_name, _parse_ids(spec, selector)


def _unknown_selector(spec: str, selector: str) -> UsageError:
    """The error for a word that is no selector (`dynamic:vall`), naming the one meant when it is close."""
    close = difflib.get_close_matches(selector, (*SPLIT_NAMES, ALL), n=1, cutoff=0.6)
    meant = f"did you mean {close[0]!r}?" if close else f"selectors are {_SELECTORS} or ids;"
    return UsageError(f"bad world spec {spec!r}: unknown selector {selector!r}, {meant} {_SPEC_FORMS}")


def _bare(spec: str, text: str, default_set: str) -> tuple[str, str]:
    """A spec without `SET:`: a selector of `default_set`, or a set's name meaning the whole set (`barn`).

    A word close to a selector (`tset`) is a typo, refused here rather than looked up as a set."""
    if text in (*SPLIT_NAMES, ALL) or not _SET_NAME.match(text):
        return default_set, text
    close = difflib.get_close_matches(text, (*SPLIT_NAMES, ALL), n=1, cutoff=0.6)
    if close:
        raise UsageError(f"bad world spec {spec!r}: did you mean {close[0]!r}? {_SPEC_FORMS}; a bare set name "
                         "means the whole set")
    return text, ALL


def _parse_ids(spec: str, selector: str) -> list[int]:
    """`3,7,12` / `0-49` / `1-3,9` -> ids, first occurrence order."""
    ids: dict[int, None] = {}
    for item in selector.split(","):
        match = _ID_ITEM.match(item.strip())
        if match is None:
            raise UsageError(f"bad world spec {spec!r}: {item.strip()!r} is not an id or a range; {_SPEC_FORMS}")
        lo = int(match.group(1))
        hi = int(match.group(2)) if match.group(2) is not None else lo
        if hi < lo:
            raise UsageError(f"bad world spec {spec!r}: range {lo}-{hi} runs backwards; {_SPEC_FORMS}")
        ids.update(dict.fromkeys(range(lo, hi + 1)))
    return list(ids)


def select_worlds(
    worlds: Sequence[World], split: Mapping[str, Sequence[int]] | None, selector: str | Sequence[int]
) -> list[World]:
    """The worlds a selector names: all (set order), a split (split order) or ids (given order).

    split: the set's named splits, None if it has none. Raises UsageError on an unknown id or split.
    """
    if not worlds:
        raise UsageError("the world set is empty")
    set_name = worlds[0].set_name
    if isinstance(selector, str):
        if selector == ALL:
            return list(worlds)
        if selector not in SPLIT_NAMES:
            raise UsageError(f"unknown selector {selector!r} for set {set_name!r}; use {_SELECTORS} or ids")
        if split is None or selector not in split:
            have = ", ".join(sorted(split)) if split else "none"
            raise UsageError(f"set {set_name!r} has no {selector!r} split (splits: {have}); use ids or 'all'")
        ids: Sequence[int] = split[selector]
    else:
        ids = selector
    by_id = {w.world_id: w for w in worlds}
    unknown = [i for i in ids if i not in by_id]
    if unknown:
        known = f"{min(by_id)}..{max(by_id)}" if len(by_id) == max(by_id) - min(by_id) + 1 else f"{len(by_id)} ids"
        listed = ", ".join(str(i) for i in unknown[:_MAX_LISTED])
        raise UsageError(f"unknown world id(s) {listed} in set {set_name!r} (it has {known})")
    return [by_id[i] for i in ids]


# ------------------------------------------------------------------------------------ the project's own set
def _worlds_dir() -> Traversable:
    """Where the project's set lives: the installed resource package, else the checkout's worlds/."""
    try:
        root = resources.files(_RESOURCE_PACKAGE)
        if root.joinpath(WORLDS_FILE).is_file():
            return root
    except ModuleNotFoundError:
        pass
    checkout = Path(__file__).resolve().parents[1] / "worlds"
    if (checkout / WORLDS_FILE).is_file():
        return checkout
    raise CbfsacError(
        f"the project's world set is missing ({_RESOURCE_PACKAGE}/{WORLDS_FILE} or {checkout / WORLDS_FILE}); "
        "regenerate it with `python scripts/generate_worlds.py`"
    )


def project_manifest() -> dict[str, Any]:
    """The project's manifest.json: generator version, seed, split, per-world parameters and metrics."""
    return json.loads(_worlds_dir().joinpath(MANIFEST_FILE).read_text(encoding="utf-8"))


def project_family(set_name: str) -> str | None:
    """The family of a set of the project's own worlds (`own`, `static` -> "static"; `dynamic`), None for any
    other set (a stored one)."""
    return PROJECT_SETS.get(set_name)


def load_project_set(set_name: str) -> list[World]:
    """The project's worlds under a set name of PROJECT_SETS (`own`, `static`, `dynamic`), in id order."""
    family = project_family(set_name)
    if family is None:
        raise UsageError(f"{set_name!r} is not one of the project's sets ({', '.join(PROJECT_SETS)})")
    return load_project_worlds(family)


def load_project_worlds(family: str = "static") -> list[World]:
    """The project's own worlds of a family, in id order: "static" (set name "own"), "dynamic" (set name
    "dynamic", same grids)."""
    if family not in _FAMILY_SET:
        raise ValueError(f"unknown world family {family!r}; families: {', '.join(_FAMILY_SET)}")
    with _worlds_dir().joinpath(WORLDS_FILE).open("rb") as handle:
        data = np.load(io.BytesIO(handle.read()), allow_pickle=False)
        arrays = {key: data[key] for key in data.files}
    return [
        World(
            set_name=_FAMILY_SET[family],
            world_id=int(arrays["world_ids"][k]),
            grid=arrays["grids"][k].astype(np.uint8),
            cspace=arrays["cspaces"][k].astype(np.uint8),
            path=arrays["paths"][k, : int(arrays["path_lengths"][k])].astype(np.int64),
            metrics=arrays["metrics"][k].astype(np.float64),
            fill=float(arrays["fill"][k]),
            smoothing=int(arrays["smoothing"][k]),
            family=family,
        )
        for k in range(len(arrays["world_ids"]))
    ]


def project_world_count() -> int:
    """How many worlds the project's own set holds (from its manifest: no grids are loaded)."""
    return len(project_manifest()["worlds"])


def project_split() -> dict[str, list[int]]:
    """The project's fixed split, shared by both families: {"train": 40 ids, "val": 50, "test": 50}, disjoint,
    in SPLIT_NAMES order (a manifest written before val existed gives train and test only)."""
    split = project_manifest()["split"]
    return {name: [int(i) for i in split[name]] for name in SPLIT_NAMES if name in split}


# ----------------------------------------------------------------------------------------- BARN directories
_BARN_FILE = re.compile(r"grid_(\d+)\.npy\Z")


def read_barn_dir(path: Path, set_name: str = "barn") -> list[World]:
    """All worlds of a BARN-format directory, validated in full before anything is returned.

    Reads grid_files/grid_i.npy (required), path_files/path_i.npy (required for every grid),
    cspace_files/cspace_i.npy (recomputed when absent) and metrics_files/metrics_i.npy (NaN when absent);
    i becomes the world id. Raises UsageError listing every bad file.
    """
    root = Path(path)
    grid_dir = root / "grid_files"
    if not grid_dir.is_dir():
        raise UsageError(f"{root} is not a BARN directory: {grid_dir} is missing")
    problems: list[str] = []
    ids: list[int] = []
    for entry in sorted(grid_dir.iterdir()):
        if entry.name.startswith("."):
            continue
        match = _BARN_FILE.match(entry.name)
        if match is None or not entry.is_file():
            problems.append(f"{entry}: not a grid_<i>.npy file")
        else:
            ids.append(int(match.group(1)))
    if not ids and not problems:
        raise UsageError(f"no grid_<i>.npy files in {grid_dir}")
    worlds = []
    for i in sorted(ids):
        world = _read_barn_world(root, i, set_name, problems)
        if world is not None:
            worlds.append(world)
    if problems:
        listed = "; ".join(problems[:_MAX_LISTED])
        more = f" (and {len(problems) - _MAX_LISTED} more)" if len(problems) > _MAX_LISTED else ""
        raise UsageError(f"cannot import {root}: {listed}{more}")
    return worlds


def _read_barn_world(root: Path, i: int, set_name: str, problems: list[str]) -> World | None:
    """World i of a BARN directory, or None after appending what is wrong with its files to `problems`."""
    n_before = len(problems)
    grid_file = root / "grid_files" / f"grid_{i}.npy"
    path_file = root / "path_files" / f"path_{i}.npy"
    cspace_file = root / "cspace_files" / f"cspace_{i}.npy"
    metrics_file = root / "metrics_files" / f"metrics_{i}.npy"
    grid = _load_occupancy(grid_file, problems)
    if not path_file.is_file():
        problems.append(f"{path_file}: missing (every grid needs its path)")
        return None
    raw_path = _load_npy(path_file, problems)
    cspace = _load_occupancy(cspace_file, problems) if cspace_file.exists() else None
    metrics = _load_metrics(metrics_file, problems) if metrics_file.exists() else np.full(len(METRIC_NAMES), np.nan)
    if grid is None or raw_path is None or len(problems) > n_before:
        return None
    cspace = configuration_space(grid) if cspace is None else cspace
    path = _check_path(path_file, raw_path, cspace, problems)
    if path is None:
        return None
    return World(set_name, i, grid, cspace, path, metrics)


def _load_npy(file: Path, problems: list[str]) -> np.ndarray | None:
    """The array in a .npy file, or None after noting why it cannot be read."""
    try:
        return np.load(file, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        problems.append(f"{file}: unreadable as .npy ({type(exc).__name__}: {exc})")
        return None


def _load_occupancy(file: Path, problems: list[str]) -> np.ndarray | None:
    """A (30, 30) 0/1 integer or bool grid as uint8, or None after noting what is wrong."""
    array = _load_npy(file, problems)
    if array is None:
        return None
    if array.shape != BARN_SHAPE:
        problems.append(f"{file}: shape {array.shape}, expected {BARN_SHAPE}")
    elif not (np.issubdtype(array.dtype, np.integer) or array.dtype == np.bool_):
        problems.append(f"{file}: dtype {array.dtype}, expected integer or bool")
    elif not np.isin(array, (0, 1)).all():
        problems.append(f"{file}: values other than 0 and 1")
    else:
        return array.astype(np.uint8)
    return None


def _load_metrics(file: Path, problems: list[str]) -> np.ndarray | None:
    """Five real metrics, or None after noting what is wrong."""
    array = _load_npy(file, problems)
    if array is None:
        return None
    if array.shape != (len(METRIC_NAMES),) or not np.issubdtype(array.dtype, np.number):
        problems.append(f"{file}: expected {len(METRIC_NAMES)} numbers, got shape {array.shape} {array.dtype}")
        return None
    return array.astype(np.float64)


def _check_path(file: Path, path: np.ndarray, cspace: np.ndarray, problems: list[str]) -> np.ndarray | None:
    """An (n, 2) integer path of free C-space cells with 8-connected (or repeated) steps, or None."""
    if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
        problems.append(f"{file}: shape {path.shape}, expected (n >= 2, 2) (row, col) cells")
    elif not np.issubdtype(path.dtype, np.integer):
        problems.append(f"{file}: dtype {path.dtype}, expected integer")
    elif (path < 0).any() or (path >= np.array(cspace.shape)).any():
        problems.append(f"{file}: cells outside the {cspace.shape[0]}x{cspace.shape[1]} grid")
    elif cspace[path[:, 0], path[:, 1]].any():
        problems.append(f"{file}: path crosses blocked C-space cells")
    elif (np.abs(np.diff(path, axis=0)) > 1).any():
        problems.append(f"{file}: steps longer than one cell (path must be 8-connected)")
    else:
        return path.astype(np.int64)
    return None
