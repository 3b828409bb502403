"""The report's sentences: what few episodes mean, what the BARN score is, which rows and sweeps are missing and
the command that fills each, and the small text helpers the captions share.
"""

from __future__ import annotations

import pandas as pd

from cbfsac_cli.modes import ZCBF_CONTROLLERS, CbfMode, ControllerName
from cbfsac_cli.report import tables

#: Rows with fewer episodes than this are marked as too few to compare with the paper: at N = 50 (one episode
#: per test world) the 95% Wilson interval of a 0.8 success rate is already +-0.11 wide, at N = 3 it is [0.44, 1].
FEW_EPISODES: int = 50
#: What the Table I display says beside the interval of a row with fewer than FEW_EPISODES episodes.
FEW_MARK: str = "few episodes"
#: What the BARN score is, for the reader of Table I (geometry.barn.barn_score).
BARN_SCORE_NOTE: str = (
    "BARN score: success x OT / clip(T, 2 OT, 8 OT) per episode (T the time to goal, OT the time BARN's reference "
    "path takes at 2 m/s), averaged per world first, then across worlds: 0 for a failure, 0.125 to 0.5 for a "
    "success, so its maximum is 0.5 (every episode a success within 2 OT), not 1. \"BARN 4 OT\" is the 2022-2023 "
    "Challenge's score, clip(T, 4 OT, 8 OT), at most 0.25: the metric of the organisers' published baselines "
    "(their DWA: 0.16-0.17).")


def few_rows(table: pd.DataFrame) -> pd.DataFrame:
    """The Table I rows with fewer than FEW_EPISODES episodes."""
    return table[table["episodes"] < FEW_EPISODES]


def how_many_few(table: pd.DataFrame) -> str:
    """"All 4" or "1 of 4": how many Table I rows have few episodes."""
    count = len(few_rows(table))
    return f"All {count}" if count == len(table) else f"{count} of {len(table)}"


def few_note(table: pd.DataFrame) -> str | None:
    """One sentence on the rows with few episodes (None when there are none)."""
    few = few_rows(table)
    if few.empty:
        return None
    rows = ", ".join(f"{label} N = {n}" for label, n in zip(few["label"], few["episodes"], strict=True))
    return (f"{how_many_few(table)} rows have fewer than {FEW_EPISODES} episodes ({rows}; marked "
            f"\"{FEW_MARK}\"): their success rate is uncertain by as much as its 95% Wilson interval shows, "
            "so it is no measurement to set beside the paper's figure; more worlds or trials "
            "(e.g. --worlds test --trials 5) narrow it.")


def missing_notes(table: pd.DataFrame) -> list[str]:
    """A sentence per missing Table I row with the command that would fill it; SAC rows are named first."""
    hints = tables.missing_rows(table)
    notes = []
    if not (table["cbf_mode"] == CbfMode.sac.value).any():
        sac = [command for label, command in hints if "SAC" in label and "(" not in label]
        notes.append(f"no SAC rows: run {sac[0]}" if sac else "no SAC rows")
    notes += [f"missing row {label}: run {command}" for label, command in hints]
    return notes


#: The command a missing alpha sweep is filled with (the protocol of the other hints: the test worlds, 5 trials).
SWEEP_HINT: str = "cbfsac sweep --controller {controller} --steps 5 --worlds test --trials 5"


def sweep_notes(sweep: pd.DataFrame, frame: pd.DataFrame) -> list[str]:
    """A sentence per ZCBF controller (of those in the report, MPC when none is) without an alpha sweep, with
    the command that makes one."""
    swept = set(sweep["controller"])
    present = [c for c in ZCBF_CONTROLLERS if (frame["controller"] == c).any()] or [ControllerName.mpc.value]
    if not swept:
        commands = " or ".join(SWEEP_HINT.format(controller=c) for c in present)
        return [f"alpha sweep figure missing: no sweep runs in the selected eval runs; run {commands}"]
    return [f"no {c.upper()} alpha sweep: run {SWEEP_HINT.format(controller=c)}" for c in present if c not in swept]


def several_per_world(common: pd.DataFrame) -> bool:
    """Whether several controllers (or robots) share the worlds of `common` (a row per controller-world pair)."""
    return len(common) > len(common[tables.WORLD_KEY].drop_duplicates())


def common_worlds_text(common: pd.DataFrame) -> str:
    """How many worlds the SAC and const rows share: "3 worlds", or "3 worlds (6 controller-world pairs)"."""
    worlds = len(common[tables.WORLD_KEY].drop_duplicates())
    text = f"{worlds} world" + ("" if worlds == 1 else "s")
    return f"{text} ({len(common)} controller-world pairs)" if several_per_world(common) else text


def time_span(start: float, end: float) -> str:
    """A time interval as text at 0.1 s: "2.6-13.2 s", or "4.5 s" when both ends print alike (one cycle)."""
    a, b = f"{start:.1f}", f"{end:.1f}"
    return f"{a} s" if a == b else f"{a}-{b} s"
