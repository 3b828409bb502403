"""runtime.policy, the one resolver of a policy spec: `latest` for a controller or a version number checked against
it, with one wording of each error, for eval (weights), collect and train (agents) and `policy export`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cbfsac_cli.config import load_config
from cbfsac_cli.errors import UsageError
from cbfsac_cli.runtime import policy
from cbfsac_cli.runtime.learning import learner, train
from cbfsac_cli.store import open_store, save_policy


@pytest.fixture(scope="module")
def blob() -> bytes:
    return learner.new_agent(load_config(), "mpc", seed=0).state_dict_bytes()


@pytest.fixture
def engine(tmp_path: Path):  # noqa: ANN201 - an Engine
    return open_store(f"sqlite:///{tmp_path / 'policies.db'}", create=True)


def test_latest_is_the_newest_of_the_controller(engine, blob: bytes) -> None:  # noqa: ANN001
    first = save_policy(engine, blob, None, 0, "mpc", None)
    pd = save_policy(engine, blob, None, 0, "pd", None)
    assert policy.has_policy(engine, "mpc") and policy.has_policy(engine, "pd") and not policy.has_policy(engine, "dwa")
    assert policy.resolve(engine, "latest", "mpc")[0] == policy.resolve(engine, None, "mpc")[0] == first
    number, weights, meta = policy.resolve(engine, "latest", "pd")
    assert (number, weights, meta.controller) == (pd, blob, "pd")
    assert policy.load_agent(engine, "latest", "pd")[0] == pd and policy.load_agent(engine, "latest")[0] == pd
    assert policy.resolve(engine, str(first), "mpc")[0] == policy.resolve(engine, first, "mpc")[0] == first


def test_the_errors_are_worded_once(engine, blob: bytes) -> None:  # noqa: ANN001
    with pytest.raises(UsageError, match=r"^the store holds no pd policy yet: train one with "
                                         r"`cbfsac collect --controller pd`$"):
        policy.resolve(engine, "latest", "pd")
    with pytest.raises(UsageError, match=r"^--policy must be 'latest' or a version number, not 'v2'$"):
        policy.resolve(engine, "v2", "mpc", option="--policy")
    with pytest.raises(UsageError, match=r"^policy must be 'latest' or a version number, not 'v2'$"):
        policy.load_agent(engine, "v2")
    # a number the empty store lacks: the error names no controller (the number is what is missing)
    with pytest.raises(UsageError, match=r"^no policy in the store yet: `cbfsac collect --controller mpc`"):
        policy.load_agent(engine, 3, "pd")
    mpc = save_policy(engine, blob, None, 0, "mpc", None)
    for call in (lambda: policy.resolve(engine, mpc, "pd"), lambda: policy.load_agent(engine, mpc, "pd"),
                 lambda: train.train_once(engine, load_config(), "pd", 1, str(mpc), 0, None)):
        with pytest.raises(UsageError, match=rf"^policy {mpc} was trained for mpc, not pd$"):
            call()


def test_a_version_without_a_controller_acts_for_any_but_trains_only_the_mpc(engine, blob: bytes) -> None:  # noqa: ANN001
    version = save_policy(engine, blob, None, 0, None, None)
    assert policy.resolve(engine, version, "pd", unrecorded_ok=True)[0] == version  # eval acts with it
    assert policy.policy_controller(policy.load_agent(engine, version, "mpc")[2]) == "mpc"
    with pytest.raises(UsageError, match=rf"^policy {version} was trained for None, not pd$"):
        policy.load_agent(engine, version, "pd")


def test_a_superseded_version_is_refused_for_training_before_its_controller_is_checked(engine, blob: bytes
                                                                                       ) -> None:  # noqa: ANN001
    agent = learner.new_agent(load_config(), "mpc", seed=0)
    first = learner.save_agent(engine, agent, None, 0, "mpc", {}, None)
    learner.save_agent(engine, agent, first, 0, "mpc", {}, None)
    s = np.zeros((1, 9))
    np.testing.assert_array_equal(policy.load_agent(engine, first, "mpc")[1].act(s, deterministic=True),
                                  agent.act(s, deterministic=True))
    with pytest.raises(UsageError, match=f"policy version {first} was superseded"):
        policy.load_agent(engine, first, "pd", for_training=True)
    assert learner.load_agent is policy.load_agent  # where bench/ loads agents from
