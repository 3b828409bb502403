"""The asynchronous learner's failure reaches the command with the exit code of its kind: 3 for the store (a full
disk, the server gone), as every other store error, 1 for anything else."""

from __future__ import annotations

from sqlalchemy.exc import OperationalError

from cbfsac_cli.runtime.learning.async_learner import LearnerError, _error_message


def test_a_full_disk_under_the_learner_is_a_store_error() -> None:
    full = OperationalError("INSERT INTO policies ...", {}, Exception("database or disk is full"))
    message = _error_message(full, "sqlite:////data/store.db")
    assert message["exit_code"] == 3
    assert message["reason"].startswith("cannot use store sqlite:////data/store.db: database or disk is full")


def test_any_other_failure_of_the_learner_exits_1() -> None:
    message = _error_message(ValueError("a batch of NaN"), "sqlite:////data/store.db")
    assert message == {"kind": "error", "reason": "ValueError: a batch of NaN", "exit_code": 1}
    assert LearnerError("x", exit_code=message["exit_code"]).exit_code == 1
    assert LearnerError("x", exit_code=3).exit_code == 3
