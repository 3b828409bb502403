"""SAC networks, update, checkpoint bytes and the torch.export actor (rl/networks.py, sac.py, serialize.py)."""

from __future__ import annotations

import json
import logging
import math
import subprocess
import sys
import textwrap
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from cbfsac_cli.rl.alpha_update import AlphaBounds, alpha_dot_from_action
from cbfsac_cli.rl.networks import LOG_STD_MAX, Actor
from cbfsac_cli.rl.sac import Batch, SACAgent, SACParams, polyak_update
from cbfsac_cli.rl.serialize import ACTOR_FORMAT, export_actor, load_actor
from cbfsac_cli.rl.state import StateNormalisation

# small networks keep the suite fast; the class is the same one the trainer uses at (256, 256)
PARAMS = SACParams(hidden_sizes=(64, 64), lr=3e-4, gamma=0.99, tau=0.005, target_entropy=-1.0,
                   initial_beta=1.0)
NORM = StateNormalisation(v_max=2.0, a_max=3.0, omega_max=2.0, d_max=5.0, alpha_min=0.025, alpha_max=0.5,
                          h_scale=1.0)
BOUNDS = AlphaBounds(alpha_min=0.025, alpha_max=0.5, alpha_dot_min=-0.3, alpha_dot_max=0.3)


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Tiny networks: a second OpenMP thread only adds contention on a shared machine (~5x slower here)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def raw_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Plausible raw 9-dim states in physical units."""
    lo = np.array([-math.pi, -0.5, -3.0, -2.0, 0.0, -math.pi, 0.0, 0.025, -0.5])
    hi = np.array([math.pi, 2.0, 3.0, 2.0, 6.0, math.pi, 1.0, 0.5, 3.0])
    return rng.uniform(lo, hi, size=(n, 9))


def make_batch(rng: np.random.Generator, n: int, obs_dim: int = 9) -> Batch:
    s = raw_states(rng, n) if obs_dim == 9 else rng.normal(size=(n, obs_dim))
    s_next = raw_states(rng, n) if obs_dim == 9 else rng.normal(size=(n, obs_dim))
    return Batch(s=s, a=rng.uniform(-1, 1, (n, 1)), r=rng.normal(size=n), s_next=s_next,
                 done=(rng.uniform(size=n) < 0.1).astype(np.float64))


def make_agent(seed: int = 0) -> SACAgent:
    return SACAgent(9, 1, PARAMS, seed, normalisation=NORM, alpha_bounds=BOUNDS)


def all_tensors(agent: SACAgent) -> list[torch.Tensor]:
    nets = [agent.actor, agent.qf1, agent.qf2, agent.qf1_target, agent.qf2_target]
    return [t for net in nets for t in net.state_dict().values()] + [agent.log_beta]


def test_actions_are_in_unit_interval_with_the_right_shapes() -> None:
    agent, rng = make_agent(), np.random.default_rng(1)
    s = raw_states(rng, 32)
    for deterministic in (True, False):
        a = agent.act(s, deterministic)
        assert a.shape == (32, 1) and np.all(np.abs(a) <= 1.0)
        assert agent.act(s[0], deterministic).shape == (1,)
    np.testing.assert_array_equal(agent.act(s, True), agent.act(s, True))
    assert not np.array_equal(agent.act(s, False), agent.act(s, False))


def test_seed_makes_init_reproducible_and_leaves_global_rng_alone() -> None:
    before = torch.get_rng_state()
    a, b, c = make_agent(7), make_agent(7), make_agent(8)
    assert torch.equal(before, torch.get_rng_state())
    assert all(torch.equal(x, y) for x, y in zip(all_tensors(a), all_tensors(b), strict=True))
    assert not torch.equal(a.actor.mean_head.weight, c.actor.mean_head.weight)
    assert isinstance(SACAgent(9, 1, PARAMS, None).seed, int)


def test_tanh_log_prob_matches_torch_distributions() -> None:
    torch.manual_seed(0)
    actor = Actor(3, 2, (16,))
    obs = torch.randn(64, 3)
    action, log_prob = actor.sample(obs, torch.Generator().manual_seed(3))
    mean, log_std = actor(obs)
    reference = TransformedDistribution(Normal(mean, log_std.exp()), [TanhTransform()])
    # compare away from |a| -> 1 where atanh (used by the reference) loses precision
    ok = action.abs().max(dim=-1).values < 0.999
    expected = reference.log_prob(action).sum(-1)
    torch.testing.assert_close(log_prob[ok], expected[ok], rtol=1e-4, atol=1e-4)


def test_log_std_is_clamped() -> None:
    actor = Actor(3, 1, (8,))
    with torch.no_grad():
        actor.log_std_head.bias.fill_(100.0)
    _, log_std = actor(torch.zeros(2, 3))
    assert torch.all(log_std == LOG_STD_MAX)


def test_polyak_update_hand_computed() -> None:
    source, target = [torch.nn.Parameter(torch.tensor([2.0]))], [torch.nn.Parameter(torch.tensor([1.0]))]
    polyak_update(source, target, 0.25)
    assert target[0].item() == pytest.approx(1.25)


def test_terminal_transitions_do_not_bootstrap_but_timeouts_do() -> None:
    agent = make_agent()
    s_next = agent.normaliser(torch.as_tensor(raw_states(np.random.default_rng(0), 8), dtype=torch.float32))
    r = torch.arange(8, dtype=torch.float32)
    beta = torch.tensor(1.0)
    terminal = agent.td_target(r, s_next, torch.ones(8), beta)
    truncated = agent.td_target(r, s_next, torch.zeros(8), beta)
    assert torch.equal(terminal, r)
    assert not torch.allclose(truncated, r)


def test_critic_loss_falls_on_a_fixed_batch() -> None:
    params = SACParams(hidden_sizes=(32, 32), lr=1e-3, gamma=0.99, tau=0.005, target_entropy=-1.0,
                       initial_beta=1.0)
    agent = SACAgent(9, 1, params, 0, normalisation=NORM, alpha_bounds=BOUNDS)
    batch = make_batch(np.random.default_rng(2), 64)
    losses = [agent.update(batch) for _ in range(150)]
    first = np.mean([x["qf1_loss"] + x["qf2_loss"] for x in losses[:10]])
    last = np.mean([x["qf1_loss"] + x["qf2_loss"] for x in losses[-10:]])
    assert last < 0.7 * first
    assert agent.n_updates == 150
    assert set(losses[0]) >= {"qf1_loss", "qf2_loss", "actor_loss", "beta_loss", "beta", "entropy"}


def test_temperature_falls_while_entropy_exceeds_target() -> None:
    agent, batch = make_agent(), make_batch(np.random.default_rng(3), 64)
    out = [agent.update(batch) for _ in range(3)]
    assert out[0]["entropy"] > PARAMS.target_entropy
    assert agent.beta < PARAMS.initial_beta


def test_generic_dimensions_pendulum_shape() -> None:
    agent = SACAgent(3, 1, PARAMS, 0)
    out = agent.update(make_batch(np.random.default_rng(4), 32, obs_dim=3))
    assert all(math.isfinite(v) for v in out.values())
    assert agent.act(np.zeros(3), True).shape == (1,)
    with pytest.raises(ValueError, match="9-dim state"):
        SACAgent(3, 1, PARAMS, 0, normalisation=NORM)


def test_bytes_round_trip_resumes_training_exactly() -> None:
    rng = np.random.default_rng(5)
    agent = make_agent()
    for _ in range(3):
        agent.update(make_batch(rng, 32))
    agent.act(raw_states(rng, 4), False)  # advance the acting RNG too
    clone = SACAgent.from_bytes(agent.state_dict_bytes())
    assert (clone.params, clone.normalisation, clone.alpha_bounds) == (PARAMS, NORM, BOUNDS)
    assert clone.n_updates == agent.n_updates == 3

    s = raw_states(rng, 16)
    np.testing.assert_array_equal(agent.act(s, True), clone.act(s, True))
    np.testing.assert_array_equal(agent.act(s, False), clone.act(s, False))
    for _ in range(5):
        batch = make_batch(rng, 32)
        assert agent.update(batch) == clone.update(batch)
    for x, y in zip(all_tensors(agent), all_tensors(clone), strict=True):
        assert torch.equal(x, y)
    np.testing.assert_array_equal(agent.act(s, True), clone.act(s, True))


def test_from_bytes_rejects_foreign_bytes() -> None:
    with pytest.raises(ValueError, match="checkpoint"):
        SACAgent.from_bytes(b"not a checkpoint")


def test_exported_actor_matches_agent_in_physical_units() -> None:
    agent, rng = make_agent(), np.random.default_rng(6)
    agent.update(make_batch(rng, 32))
    module, meta = load_actor(export_actor(agent))
    s = raw_states(rng, 50)
    s[0, 4], s[1, 8] = 40.0, -3.0  # outside the normalisation ranges: clipping / tanh must match too
    expected = alpha_dot_from_action(agent.act(s, True), BOUNDS)
    got = module(torch.as_tensor(s, dtype=torch.float32)).numpy()
    assert got.shape == (50, 1)
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7)
    assert np.all(np.abs(got) <= 0.3 + 1e-6)
    one = module(torch.as_tensor(s[:1], dtype=torch.float32))  # a single state is a batch of one
    assert one.shape == (1, 1)
    np.testing.assert_allclose(one.numpy(), expected[:1], rtol=1e-5, atol=1e-7)
    assert meta["alpha_bounds"] == BOUNDS.to_dict() and meta["normalisation"] == NORM.to_dict()
    assert meta["format"] == ACTOR_FORMAT


def test_export_needs_bounds() -> None:
    with pytest.raises(ValueError, match="AlphaBounds"):
        export_actor(SACAgent(9, 1, PARAMS, 0, normalisation=NORM))


def test_export_and_load_warn_of_nothing(caplog: pytest.LogCaptureFixture) -> None:
    """torch.jit printed its deprecation warning on every export; torch.export is what torch recommends."""
    agent = make_agent()
    with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.WARNING):
        warnings.simplefilter("always")  # a warning shown once per process elsewhere is counted here too
        module, _ = load_actor(export_actor(agent))
        module(torch.zeros(3, 9))
    assert [str(w.message) for w in caught] == []
    assert [r.getMessage() for r in caplog.records] == []  # torch.export logs its complaints, e.g. a file name


def test_exported_actor_runs_with_torch_alone(tmp_path: Path) -> None:
    """What a robot does: load the .pt2 file with torch only (cbfsac unimportable), run a batch and one state."""
    agent = make_agent()
    blob_path = tmp_path / "actor.pt2"
    blob_path.write_bytes(export_actor(agent))
    states = raw_states(np.random.default_rng(7), 4)
    expected = alpha_dot_from_action(agent.act(states, True), BOUNDS)
    script = textwrap.dedent(f"""
        import json, sys
        sys.modules["cbfsac_cli"] = None  # any import of the package would now fail
        import torch
        actor = torch.export.load({str(blob_path)!r}).module()
        states = torch.tensor({states.tolist()!r}, dtype=torch.float32)
        batch, single = actor(states), actor(states[:1])
        print(json.dumps({{"shape": list(batch.shape), "single_shape": list(single.shape),
                           "values": batch.tolist(), "single": single.tolist()}}))
    """)
    out = subprocess.run([sys.executable, "-W", "always", "-c", script], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["shape"] == [4, 1] and result["single_shape"] == [1, 1]
    np.testing.assert_allclose(result["values"], expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(result["single"], expected[:1], rtol=1e-5, atol=1e-7)
    assert "warn" not in out.stderr.lower() and "deprecat" not in out.stderr.lower(), out.stderr
