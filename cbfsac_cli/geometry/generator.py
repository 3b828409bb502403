"""BARN's cellular-automaton world generator (Perille et al., SSRR 2020), reproducible from a seed.

One world: rows 0 and 29 filled, every other cell filled with probability p; s synchronous smoothing steps
over the 8-neighbour count (>= 5 filled -> fill, <= 1 -> clear, else unchanged). Neighbours beyond rows 0/29
count as filled (the side walls continue); neighbours beyond columns 0/29 count as free (the corridor is open
at both ends), as in BARN's generator. C-space = the grid dilated by a 5x5 square. A map is kept only if the
largest 4-connected free C-space region touching column 0 is the one touching column 29 (two regions of the
same free space overlap only if they are equal); the start row is drawn from that region's cells in column 0,
the end row from its cells in column 29, and an A* path between them must exist. The stored path repeats its
first point, as BARN's path files do.

World k of a set uses pair (p, s) = PARAMETER_PAIRS[k // WORLDS_PER_PAIR] and its own generator seeded from
(seed, k), so any world can be regenerated alone.

The set's splits (project_splits): train and test drawn together by stratified_split, then val from the worlds
neither uses by stratified_pick, each from its own random stream, so adding val left train and test as they were.

Pure: numpy and scipy.ndimage; randomness only from the Generator passed in or derived from the seed.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import label, maximum_filter

from cbfsac_cli.geometry.astar import astar_path
from cbfsac_cli.geometry.metrics import barn_metrics

#: Bump when generated worlds change for the same seed.
GENERATOR_VERSION: str = "1"
ROWS: int = 30
COLS: int = 30
#: Robot footprint: 2 cells each side of its centre cell (5x5).
ROBOT_RADIUS_CELLS: int = 2
FILL_PROBABILITIES: tuple[float, ...] = (0.15, 0.20, 0.25, 0.30)
SMOOTHING_STEPS: tuple[int, ...] = (2, 3, 4)
#: (p, s) in BARN's order: p outer, s inner.
PARAMETER_PAIRS: tuple[tuple[float, int], ...] = tuple((p, s) for p in FILL_PROBABILITIES for s in SMOOTHING_STEPS)
WORLDS_PER_PAIR: int = 25
N_WORLDS: int = WORLDS_PER_PAIR * len(PARAMETER_PAIRS)
#: Give up on a world after this many rejected maps (never reached in practice: ~1-3 tries are typical).
MAX_ATTEMPTS: int = 10_000


@dataclass(frozen=True)
class GeneratedWorld:
    """One accepted map. grid/cspace: (30, 30) uint8; path: (n, 2) int64 (row, col) with the first point
    repeated; metrics: the five BARN metrics (METRIC_NAMES order); attempts: maps drawn until this one."""

    world_id: int
    fill: float
    smoothing: int
    grid: np.ndarray
    cspace: np.ndarray
    path: np.ndarray
    metrics: np.ndarray
    attempts: int


def random_fill(rng: np.random.Generator, fill: float, rows: int = ROWS, cols: int = COLS) -> np.ndarray:
    """Initial map: each cell filled with probability `fill`, rows 0 and rows-1 filled (side walls)."""
    grid = (rng.random((rows, cols)) < fill).astype(np.uint8)
    grid[0, :] = 1
    grid[-1, :] = 1
    return grid


def filled_neighbours(grid: np.ndarray) -> np.ndarray:
    """Per cell, the number of filled cells among its 8 neighbours; beyond the first/last row counts filled,
    beyond the first/last column counts free."""
    rows, cols = np.shape(grid)
    padded = np.zeros((rows + 2, cols + 2), dtype=np.int16)  # free beyond the columns
    padded[[0, -1], :] = 1  # filled beyond the rows, corners included
    padded[1:-1, 1:-1] = grid
    rows3 = padded[:-2] + padded[1:-1] + padded[2:]  # 3-row sums
    box = rows3[:, :-2] + rows3[:, 1:-1] + rows3[:, 2:]  # 3x3 box sums
    return box - padded[1:-1, 1:-1]


def smoothing_step(grid: np.ndarray) -> np.ndarray:
    """One synchronous automaton step: >= 5 filled neighbours -> fill, <= 1 -> clear, else unchanged."""
    count = filled_neighbours(grid)
    out = np.asarray(grid, dtype=np.uint8).copy()
    out[count >= 5] = 1
    out[count <= 1] = 0
    return out


def cellular_automaton(rng: np.random.Generator, fill: float, smoothing: int) -> np.ndarray:
    """A smoothed random map (rows x cols uint8, 1 = obstacle)."""
    grid = random_fill(rng, fill)
    for _ in range(smoothing):
        grid = smoothing_step(grid)
    return grid


def configuration_space(grid: np.ndarray, robot_radius: int = ROBOT_RADIUS_CELLS) -> np.ndarray:
    """Cells where the robot's (2r+1)^2 square footprint touches an obstacle (uint8, 1 = blocked)."""
    blocked = (np.asarray(grid) != 0).astype(np.uint8)
    return maximum_filter(blocked, size=2 * robot_radius + 1, mode="constant", cval=0)


def largest_region_touching(regions: np.ndarray, col: int) -> int:
    """Label of the largest region with a cell in column `col` (ties: the one met first going down the
    column), or 0 if none."""
    labels = [int(x) for x in dict.fromkeys(regions[:, col].tolist()) if x != 0]
    if not labels:
        return 0
    sizes = np.bincount(regions.ravel())
    return max(labels, key=lambda lab: sizes[lab])  # max keeps the first of equal sizes


def try_world(
    rng: np.random.Generator, fill: float, smoothing: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """One draw of the generator: (grid, cspace, path) if the map is kept, else None."""
    grid = cellular_automaton(rng, fill, smoothing)
    cspace = configuration_space(grid)
    regions, _ = label(cspace == 0)  # default structure: 4-connected
    left = largest_region_touching(regions, 0)
    right = largest_region_touching(regions, grid.shape[1] - 1)
    if left == 0 or left != right:
        return None
    start_rows = np.flatnonzero(regions[:, 0] == left)
    end_rows = np.flatnonzero(regions[:, -1] == right)
    start = (int(rng.choice(start_rows)), 0)
    end = (int(rng.choice(end_rows)), grid.shape[1] - 1)
    path = astar_path(cspace, start, end)
    if path is None:
        return None
    return grid, cspace, np.vstack((path[:1], path))


def world_rng(seed: int, world_id: int) -> np.random.Generator:
    """The generator of world `world_id` of the set with `seed`: independent of every other world."""
    return np.random.default_rng(np.random.SeedSequence([seed, world_id]))


def parameters_of(world_id: int) -> tuple[float, int]:
    """(fill p, smoothing s) of world `world_id` (0 .. N_WORLDS-1)."""
    if not 0 <= world_id < N_WORLDS:
        raise ValueError(f"world id {world_id} outside 0..{N_WORLDS - 1}")
    return PARAMETER_PAIRS[world_id // WORLDS_PER_PAIR]


def generate_world(seed: int, world_id: int) -> GeneratedWorld:
    """World `world_id` of the set with `seed`: draw maps from its own generator until one is kept."""
    fill, smoothing = parameters_of(world_id)
    rng = world_rng(seed, world_id)
    for attempt in range(1, MAX_ATTEMPTS + 1):
        kept = try_world(rng, fill, smoothing)
        if kept is not None:
            grid, cspace, path = kept
            return GeneratedWorld(
                world_id, fill, smoothing, grid, cspace, path, barn_metrics(cspace, path), attempts=attempt
            )
    raise RuntimeError(f"no valid map for world {world_id} in {MAX_ATTEMPTS} attempts")


def generate_world_set(seed: int, world_ids: range | list[int] | None = None) -> list[GeneratedWorld]:
    """Worlds `world_ids` (default all N_WORLDS) of the set with `seed`."""
    ids = range(N_WORLDS) if world_ids is None else world_ids
    return [generate_world(seed, k) for k in ids]


#: Sign of each metric (METRIC_NAMES order) in the difficulty score: +1 where a larger value is harder.
DIFFICULTY_SIGNS: tuple[int, ...] = (-1, -1, +1, -1, +1)


def difficulty_scores(metrics: np.ndarray) -> np.ndarray:
    """Per world, the mean of the signed z-scores of its five metrics over the set [-]; higher = harder.

    metrics: (n_worlds, 5) in METRIC_NAMES order.
    """
    m = np.asarray(metrics, dtype=float)
    z = (m - m.mean(axis=0)) / np.where(m.std(axis=0) > 0, m.std(axis=0), 1.0)
    return (z * np.asarray(DIFFICULTY_SIGNS)).mean(axis=1)


def _share(total: int, n_groups: int, rng: np.random.Generator) -> np.ndarray:
    """`total` items over `n_groups` groups as evenly as possible; the remainder goes to random groups."""
    counts = np.full(n_groups, total // n_groups)
    counts[rng.permutation(n_groups)[: total % n_groups]] += 1
    return counts


def stratified_split(
    difficulty: np.ndarray, groups: np.ndarray, rng: np.random.Generator, n_train: int = 40, n_test: int = 50
) -> dict[str, list[int]]:
    """Disjoint train/test world indices spread over generator parameters and difficulty.

    groups: per world, its (p, s) pair index. Each group gets an even share of the train and test worlds;
    within a group, the worlds sorted by difficulty are cut into as many strata as it contributes worlds and
    one world is drawn from each stratum, then the draws are dealt to train and test at random.
    """
    groups = np.asarray(groups)
    labels = np.unique(groups)
    train_counts = _share(n_train, len(labels), rng)
    test_counts = _share(n_test, len(labels), rng)
    train: list[int] = []
    test: list[int] = []
    for group, k_train, k_test in zip(labels, train_counts, test_counts, strict=True):
        members = _members(groups, group, k_train + k_test)
        dealt = rng.permutation(_one_per_stratum(members, difficulty, k_train + k_test, rng))
        train.extend(int(k) for k in dealt[:k_train])
        test.extend(int(k) for k in dealt[k_train:])
    return {"train": sorted(train), "test": sorted(test)}


def stratified_pick(
    difficulty: np.ndarray, groups: np.ndarray, rng: np.random.Generator, n: int, taken: Collection[int] = ()
) -> list[int]:
    """`n` world indices outside `taken`, sorted, spread over generator parameters and difficulty.

    stratified_split's rule for one more split: each group gets an even share of the n worlds (the remainder
    to random groups); within a group, its worlds not taken, sorted by difficulty, are cut into as many strata
    as it contributes and one world is drawn from each stratum.
    """
    groups = np.asarray(groups)
    labels = np.unique(groups)
    free = ~np.isin(np.arange(len(groups)), np.asarray(list(taken), dtype=int))
    picks: list[int] = []
    for group, k in zip(labels, _share(n, len(labels), rng), strict=True):
        picks.extend(_one_per_stratum(_members(groups, group, int(k), free), difficulty, int(k), rng))
    return sorted(picks)


def _members(groups: np.ndarray, group: int, needed: int, free: np.ndarray | None = None) -> np.ndarray:
    """Indices of the (free) worlds of `group`; ValueError when fewer than `needed`."""
    mask = groups == group if free is None else (groups == group) & free
    members = np.flatnonzero(mask)
    if len(members) < needed:
        raise ValueError(f"group {group} has {len(members)} worlds, fewer than {needed}")
    return members


def _one_per_stratum(members: np.ndarray, difficulty: np.ndarray, k: int, rng: np.random.Generator) -> list[int]:
    """`members` sorted by difficulty, cut into k strata, one world drawn from each (in stratum order)."""
    if k == 0:
        return []
    ranked = members[np.argsort(difficulty[members], kind="stable")]
    return [int(rng.choice(stratum)) for stratum in np.array_split(ranked, k)]


#: The project's split sizes.
N_TRAIN: int = 40
N_VAL: int = 50
N_TEST: int = 50
#: Random streams of the split draws, apart from the worlds' streams (which use (seed, world_id)).
SPLIT_STREAM: int = 1_000_000
VAL_STREAM: int = 1_000_001
SPLIT_RULE: str = (
    f"{N_TRAIN} train / {N_TEST} test, even share per (fill, smoothing) pair, one world per difficulty stratum "
    f"within a pair; rng SeedSequence([seed, {SPLIT_STREAM}]); then {N_VAL} val from the worlds neither uses, "
    f"by the same rule; rng SeedSequence([seed, {VAL_STREAM}])"
)


def project_splits(seed: int, difficulty: np.ndarray, groups: np.ndarray) -> dict[str, list[int]]:
    """The set's splits {"train", "val", "test"} (sorted ids each, disjoint), as SPLIT_RULE states."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, SPLIT_STREAM]))
    split = stratified_split(difficulty, groups, rng, N_TRAIN, N_TEST)
    val_rng = np.random.default_rng(np.random.SeedSequence([seed, VAL_STREAM]))
    val = stratified_pick(difficulty, groups, val_rng, N_VAL, taken=split["train"] + split["test"])
    return {"train": split["train"], "val": val, "test": split["test"]}
