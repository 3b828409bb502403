"""cbfsac_cli.modes, the one home of the mode names: the tuples follow the enums, the layers that name modes use
these objects, and a member stands for its value anywhere a plain string does (==, hash, dict keys, pandas)."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from cbfsac_cli import modes
from cbfsac_cli.modes import CBF_MODES, CONTROLLERS, OUTCOMES, ZCBF_CONTROLLERS, CbfMode, ControllerName, Outcome


@pytest.mark.parametrize("enum", [ControllerName, CbfMode, Outcome])
def test_every_member_is_its_value_as_a_key(enum) -> None:  # noqa: ANN001
    """Enum hashes a member by its name: a member and its value are the same dict key only while they agree."""
    for member in enum:
        assert member.name == member.value and hash(member) == hash(member.value)
        assert {member.value: 1}[member] == 1 and json.dumps(member) == json.dumps(member.value)
    frame = pd.Series([m.value for m in enum])
    assert list(frame == next(iter(enum))) == [True] + [False] * (len(enum) - 1)
    assert frame.isin(list(enum)).all()


def test_the_tuples_follow_the_enums_in_their_order() -> None:
    assert CONTROLLERS == ("mpc", "pd", "dwa") and ZCBF_CONTROLLERS == ("mpc", "pd")
    assert CBF_MODES == ("none", "const", "schedule", "sac")
    assert OUTCOMES == ("success", "collision", "timeout") and modes.TERMINAL_OUTCOMES == ("success", "collision")
    assert set(modes.CBF_MODE_LABELS) == set(CBF_MODES)
    for names in (CONTROLLERS, CBF_MODES, OUTCOMES, modes.STATE_FIELDS, modes.TRACE_FIELDS):
        assert all(type(name) is str for name in names)


def test_row_labels() -> None:
    assert modes.row_label("mpc", "none") == "MPC no ZCBF" and modes.row_label("pd", "const") == "PD const alpha"
    assert modes.row_label("dwa", "none") == "DWA" and modes.row_label("mpc", "sac", "spot") == "MPC SAC (spot)"
    assert modes.row_label("pd", "schedule") == "PD schedule" and modes.row_label("pd", "other") == "PD other"


def test_the_layers_name_modes_with_these_objects() -> None:
    from cbfsac_cli import store
    from cbfsac_cli.report import tables
    from cbfsac_cli.rl import state
    from cbfsac_cli.sim.env import Status
    from cbfsac_cli.store import episodes, models

    assert store.CONTROLLERS is CONTROLLERS and store.CBF_MODES is CBF_MODES and store.OUTCOMES is OUTCOMES
    assert episodes._CHOICES == {"controller": CONTROLLERS, "cbf_mode": CBF_MODES, "outcome": OUTCOMES}
    assert store.STATE_FIELDS is models.STATE_FIELDS is state.STATE_FIELDS is modes.STATE_FIELDS
    assert store.NEXT_STATE_FIELDS is models.NEXT_STATE_FIELDS is modes.NEXT_STATE_FIELDS
    assert state.STATE_DIM == modes.STATE_DIM == 9 and tables.OUTCOMES is OUTCOMES
    assert {s.value for s in Status} - {"running"} == set(OUTCOMES)
