"""SAC networks, update, checkpoint bytes and the torch.export actor (rl/networks.py, sac.py, serialize.py); the
fast update against the plain reference (bench/sac_reference.py), and checkpoints of the two-critic layout."""

from __future__ import annotations

import importlib.util
import json
import logging
import math
import subprocess
import sys
import textwrap
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from cbfsac_cli.rl.alpha_update import AlphaBounds, alpha_dot_from_action
from cbfsac_cli.rl.networks import (
    LOG_STD_MAX,
    Actor,
    TwinQNetwork,
    single_critic_keys,
    stack_critic_tensors,
    twin_keys,
)
from cbfsac_cli.rl.sac import Batch, SACAgent, SACParams, polyak_update
from cbfsac_cli.rl.serialize import ACTOR_FORMAT, checkpoint_from_bytes, export_actor, load_actor
from cbfsac_cli.rl.state import StateNormalisation

# small networks keep the suite fast; the class is the same one the trainer uses at (256, 256)
PARAMS = SACParams(hidden_sizes=(64, 64), lr=3e-4, gamma=0.99, tau=0.005, target_entropy=-1.0,
                   initial_beta=1.0)
NORM = StateNormalisation(v_max=2.0, a_max=3.0, omega_max=2.0, d_max=5.0, alpha_min=0.025, alpha_max=0.5,
                          h_scale=1.0, relative_bearing=False)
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
    nets = [agent.actor, agent.critic, agent.critic_target]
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


# ------------------------------------------------------------------ the fast update against the plain reference
DATA = Path(__file__).parent / "data"


def reference_module() -> ModuleType:
    """bench/sac_reference.py (the pre-issue-13 update, kept outside the package for bench/sac.py)."""
    path = Path(__file__).resolve().parents[2] / "bench" / "sac_reference.py"
    spec = importlib.util.spec_from_file_location("sac_reference", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


REF = reference_module()


def critic_pair(obs_dim: int, act_dim: int, hidden: tuple[int, ...], seed: int) -> tuple[TwinQNetwork, list]:
    """Two separate reference critics with random weights, and a TwinQNetwork holding exactly those weights."""
    torch.manual_seed(seed)
    singles = [REF.QNetwork(obs_dim, act_dim, hidden) for _ in range(2)]
    twin = TwinQNetwork(obs_dim, act_dim, hidden)
    keys = single_critic_keys(len(hidden) + 1)
    stacked = stack_critic_tensors([[q.state_dict()[k] for k in keys] for q in singles])
    twin.load_state_dict(dict(zip(twin.state_dict(), stacked, strict=True)))
    return twin, singles


@settings(max_examples=40, deadline=None)
@given(hidden=st.lists(st.integers(1, 48), min_size=1, max_size=3), batch=st.integers(1, 70),
       obs_dim=st.integers(1, 9), act_dim=st.integers(1, 3), seed=st.integers(0, 2**31 - 1))
def test_twin_critic_computes_what_two_separate_critics_compute(hidden: list[int], batch: int, obs_dim: int,
                                                                act_dim: int, seed: int) -> None:
    twin, (q1, q2) = critic_pair(obs_dim, act_dim, tuple(hidden), seed)
    gen = torch.Generator().manual_seed(seed)
    obs = torch.randn(batch, obs_dim, generator=gen)
    action = (torch.rand(batch, act_dim, generator=gen) * 2 - 1).requires_grad_()
    q = twin(obs, action)
    assert q.shape == (2, batch)
    torch.testing.assert_close(q, torch.stack([q1(obs, action), q2(obs, action)]), rtol=1e-5, atol=1e-6)
    # gradients: into the weights (critic loss) and, weights detached, into the action (actor step)
    y = torch.randn(batch, generator=gen)
    (q - y).pow(2).mean(dim=1).sum().backward()
    (q1(obs, action) - y).pow(2).mean().add((q2(obs, action) - y).pow(2).mean()).backward()
    for j, single in enumerate((q1, q2)):
        got = twin.critic_state_dict(j)
        for key, param in single.named_parameters():
            torch.testing.assert_close(got[key], param.detach(), rtol=0, atol=0)
    keys = single_critic_keys(len(hidden) + 1)
    grads = stack_critic_tensors([[dict(q.named_parameters())[k].grad for k in keys] for q in (q1, q2)])
    for param, grad in zip(twin.parameters(), grads, strict=True):
        torch.testing.assert_close(param.grad, grad, rtol=1e-4, atol=1e-6)
    # detached: the actor step's dQ/da through the min, and the weights are constants of that graph
    a = action.detach().requires_grad_()
    q_min = twin(obs, a, detached=True).amin(dim=0).sum()
    assert all(g is None for g in torch.autograd.grad(q_min, list(twin.parameters()), retain_graph=True,
                                                      allow_unused=True))
    (g_twin,) = torch.autograd.grad(q_min, a)
    (g_ref,) = torch.autograd.grad(torch.min(q1(obs, a), q2(obs, a)).sum(), a)
    torch.testing.assert_close(g_twin, g_ref, rtol=1e-4, atol=1e-6)


def reference_agent(seed: int = 0, params: SACParams = PARAMS):  # noqa: ANN201 - REF.ReferenceSAC
    return REF.ReferenceSAC(9, 1, params, seed, NORM)


def reference_tensors(ref) -> dict[str, torch.Tensor]:  # noqa: ANN001
    """The reference's weights in the new agent's naming (critics stacked as TwinQNetwork holds them)."""
    keys, names = single_critic_keys(len(ref.params.hidden_sizes) + 1), twin_keys(len(ref.params.hidden_sizes) + 1)
    out = {f"actor.{k}": v for k, v in ref.actor.state_dict().items()}
    for prefix, (a, b) in (("critic", (ref.qf1, ref.qf2)), ("critic_target", (ref.qf1_target, ref.qf2_target))):
        stacked = stack_critic_tensors([[a.state_dict()[k] for k in keys], [b.state_dict()[k] for k in keys]])
        out |= {f"{prefix}.{n}": t for n, t in zip(names, stacked, strict=True)}
    return out | {"log_beta": ref.log_beta.detach()}


def agent_tensors(agent: SACAgent) -> dict[str, torch.Tensor]:
    out = {f"actor.{k}": v for k, v in agent.actor.state_dict().items()}
    out |= {f"critic.{k}": v for k, v in agent.critic.state_dict().items()}
    out |= {f"critic_target.{k}": v for k, v in agent.critic_target.state_dict().items()}
    return out | {"log_beta": agent.log_beta.detach()}


def assert_same_state(agent: SACAgent, ref, rtol: float, atol: float) -> None:  # noqa: ANN001
    mine, theirs = agent_tensors(agent), reference_tensors(ref)
    assert mine.keys() == theirs.keys()
    for key in mine:
        torch.testing.assert_close(mine[key], theirs[key], rtol=rtol, atol=atol, msg=key)


def test_same_seed_draws_the_reference_initial_weights_exactly() -> None:
    assert_same_state(make_agent(3), reference_agent(3), rtol=0.0, atol=0.0)


@pytest.mark.parametrize("hidden", [(64, 64), (256, 256), (32, 16, 8)])
def test_one_update_equals_the_reference_update(hidden: tuple[int, ...]) -> None:
    """Same seed, same batch: the same losses and the same resulting actor, critics, targets and temperature."""
    params = SACParams(hidden_sizes=hidden, lr=3e-4, gamma=0.99, tau=0.005, target_entropy=-1.0, initial_beta=1.0)
    agent = SACAgent(9, 1, params, 11, normalisation=NORM, alpha_bounds=BOUNDS)
    ref = reference_agent(11, params)
    batch = make_batch(np.random.default_rng(12), 512)
    mine, theirs = agent.update(batch), ref.update(batch)
    assert mine.keys() == theirs.keys()
    for key in mine:
        assert mine[key] == pytest.approx(theirs[key], rel=1e-5, abs=1e-6), key
    assert_same_state(agent, ref, rtol=1e-5, atol=1e-6)
    # the parameters did move (an update that changed nothing would pass the comparison too)
    assert not torch.equal(agent.actor.trunk[0].weight, reference_agent(11, params).actor.trunk[0].weight)


def test_twenty_updates_track_the_reference() -> None:
    """Float rounding differs (batched products, fused Adam) but stays rounding: after 20 updates on changing
    batches the two trajectories still agree to 1e-4."""
    agent, ref, rng = make_agent(5), reference_agent(5), np.random.default_rng(6)
    for _ in range(20):
        batch = make_batch(rng, 128)
        mine, theirs = agent.update(batch), ref.update(batch)
    for key in mine:
        assert mine[key] == pytest.approx(theirs[key], rel=1e-4, abs=1e-5), key
    assert_same_state(agent, ref, rtol=1e-4, atol=1e-5)


def test_polyak_update_moves_every_target_tensor() -> None:
    agent = make_agent()
    with torch.no_grad():
        for p in agent.critic.parameters():
            p.add_(1.0)
    before = [t.clone() for t in agent.critic_target.parameters()]
    polyak_update(list(agent.critic.parameters()), list(agent.critic_target.parameters()), 0.5)
    for b, t, p in zip(before, agent.critic_target.parameters(), agent.critic.parameters(), strict=True):
        torch.testing.assert_close(t, 0.5 * b + 0.5 * p)


def test_adam_is_fused_and_stays_fused_after_loading() -> None:
    agent = SACAgent.from_bytes(make_agent().state_dict_bytes())
    for opt in (agent.actor_optimizer, agent.q_optimizer, agent.beta_optimizer):
        assert opt.param_groups[0]["fused"] or opt.param_groups[0]["foreach"]


# ------------------------------------------------------------ checkpoints of the two-critic layout still load
def old_checkpoint() -> bytes:
    """A full checkpoint written by the pre-issue-13 SACAgent (qf1, qf2, their targets; (16, 16) networks after 3
    updates), and what that code computed on its next update (see data/README.md)."""
    return (DATA / "sac_checkpoint_twin_v1.pt").read_bytes()


def test_two_critic_checkpoint_loads_into_the_twin_layout() -> None:
    blob = old_checkpoint()
    ckpt = checkpoint_from_bytes(blob)
    assert ckpt["format"] == "cbfsac-sac-checkpoint/1" and "qf1" in ckpt and "critic" not in ckpt
    agent = SACAgent.from_bytes(blob)
    assert agent.trainable and agent.n_updates == 3
    for j, name in enumerate(("qf1", "qf2")):
        for key, value in agent.critic.critic_state_dict(j).items():
            torch.testing.assert_close(value, ckpt[name][key], rtol=0, atol=0)
    for j, name in enumerate(("qf1_target", "qf2_target")):
        for key, value in agent.critic_target.critic_state_dict(j).items():
            torch.testing.assert_close(value, ckpt[name][key], rtol=0, atol=0)
    # Adam's moments and step count carried over too: the next update is the one the old code made
    expected = json.loads((DATA / "sac_checkpoint_twin_v1_next.json").read_text())
    arrays = np.load(DATA / "sac_checkpoint_twin_v1_next.npz")
    losses = agent.update(Batch(*(arrays[k] for k in Batch._fields)))
    for key, value in expected["losses"].items():
        assert losses[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key
    for key, value in agent.critic.critic_state_dict(1).items():
        np.testing.assert_allclose(value.numpy(), np.asarray(expected["qf2_after"][key]), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(agent.actor.mean_head.bias.detach().numpy(), expected["actor_bias_after"],
                               rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(agent.act(np.full(9, 0.1), True), expected["act_deterministic_0.1"],
                               rtol=1e-5, atol=1e-6)
    # and it saves in the new layout, which loads back exactly
    again = SACAgent.from_bytes(agent.state_dict_bytes())
    assert "critic" in checkpoint_from_bytes(agent.state_dict_bytes())
    for x, y in zip(all_tensors(agent), all_tensors(again), strict=True):
        assert torch.equal(x, y)


def test_two_critic_checkpoint_slims_to_an_acting_one() -> None:
    slim = SACAgent.acting_blob(old_checkpoint())
    assert slim is not None and SACAgent.acting_blob(slim) is None
    agent = SACAgent.from_bytes(slim)
    assert not agent.trainable
    full = SACAgent.from_bytes(old_checkpoint())
    s = raw_states(np.random.default_rng(8), 5)
    np.testing.assert_array_equal(agent.act(s, True), full.act(s, True))
    module, _ = load_actor(export_actor(full))
    np.testing.assert_allclose(module(torch.as_tensor(s, dtype=torch.float32)).numpy(),
                               alpha_dot_from_action(full.act(s, True), BOUNDS), rtol=1e-5, atol=1e-7)
