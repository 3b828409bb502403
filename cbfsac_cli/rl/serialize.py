"""Policy bytes: the full training checkpoint, and the exported actor for deployment. Bytes only, no files.

* `checkpoint_to_bytes` / `checkpoint_from_bytes`: torch.save of a plain dict (tensors, numbers, strings),
  loaded with weights_only=True so a blob from the store can never run code.
* `export_actor`: raw states (B, 9) float32 in physical units -> alpha_dot (B, 1) in physical units,
  deterministic tanh(mean), normalisation and rescaling baked in, as a torch.export program (a .pt2 archive:
  torch deprecates TorchScript, torch.jit, for it). A robot needs only torch:
  `torch.export.load("actor.pt2").module()(states)`. The archive also holds the extra file `meta.json` (state
  fields, normalisation, alpha bounds, format).
"""

from __future__ import annotations

import copy
import io
import json
from typing import Any, Protocol

import torch
from torch import nn

from cbfsac_cli.errors import PolicyBlobError
from cbfsac_cli.rl.alpha_update import AlphaBounds, action_scale_offset
from cbfsac_cli.rl.networks import Actor
from cbfsac_cli.rl.state import STATE_FIELDS, StateNormalisation, StateNormaliser

#: /2: the twin critics as one TwinQNetwork (`critic`, `critic_target`); /1 held them as `qf1`, `qf2`,
#: `qf1_target`, `qf2_target` and still loads (SACAgent.from_checkpoint maps it). Acting-only checkpoints are
#: the same in both.
CHECKPOINT_FORMAT: str = "cbfsac-sac-checkpoint/2"
READABLE_CHECKPOINT_FORMATS: tuple[str, ...] = ("cbfsac-sac-checkpoint/1", CHECKPOINT_FORMAT)
#: /2: a torch.export program (.pt2) taking (B, 9); /1 was a TorchScript module.
ACTOR_FORMAT: str = "cbfsac-alpha-actor/2"
META_FILE: str = "meta.json"
#: Batch size of the example input the actor is traced with; any batch size runs (the dimension is dynamic).
_EXAMPLE_BATCH: int = 2


def checkpoint_to_bytes(ckpt: dict[str, Any]) -> bytes:
    """A checkpoint dict (SACAgent.checkpoint()) -> bytes, tagged with CHECKPOINT_FORMAT."""
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, **ckpt}, buffer)
    return buffer.getvalue()


def checkpoint_from_bytes(blob: bytes) -> dict[str, Any]:
    """Inverse of `checkpoint_to_bytes`; PolicyBlobError (a ValueError) if the bytes are not one of our checkpoints.

    The message is ours alone: torch's own text for a failed weights_only load advises `weights_only=False`,
    which would let a blob from the store run code, so it is never passed on.
    """
    try:
        ckpt = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except Exception:  # torch raises several types for corrupt or foreign archives
        raise PolicyBlobError("not a SAC checkpoint: the bytes are corrupt or truncated") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") not in READABLE_CHECKPOINT_FORMATS:
        found = ckpt.get("format") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise PolicyBlobError(f"unsupported checkpoint format {found!r}, expected {CHECKPOINT_FORMAT!r}")
    return ckpt


def check_policy_blob(blob: bytes, version: int) -> None:
    """PolicyBlobError naming policy `version` unless its stored weights decode as one of our checkpoints."""
    try:
        checkpoint_from_bytes(blob)
    except PolicyBlobError as exc:
        raise PolicyBlobError(f"policy version {version}: its stored weights are unreadable ({exc}); use another "
                              "version (`cbfsac policy list`)") from None


class ExportableAgent(Protocol):
    """What the export reads of an agent; rl.sac.SACAgent is one. A protocol, not SACAgent itself: rl.sac imports
    this module for its checkpoint bytes, and this one must not import it back."""

    obs_dim: int
    n_updates: int
    actor: Actor
    normaliser: StateNormaliser
    normalisation: StateNormalisation | None
    alpha_bounds: AlphaBounds | None


class DeployedAlphaPolicy(nn.Module):
    """alpha_dot = scale * tanh(mean(normalise(s))) + offset, for raw states s (B, 9) (in process also (9,))."""

    def __init__(self, normaliser: StateNormaliser, trunk: nn.Sequential, mean_head: nn.Linear,
                 scale: float, offset: float) -> None:
        super().__init__()
        self.normaliser, self.trunk, self.mean_head = normaliser, trunk, mean_head
        self.scale, self.offset = scale, offset

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        unit_action = torch.tanh(self.mean_head(self.trunk(self.normaliser(state))))
        return unit_action * self.scale + self.offset


def _export_bounds(agent: ExportableAgent, bounds: AlphaBounds | None) -> AlphaBounds:
    """`bounds`, else the agent's own alpha_bounds; ValueError when neither is given."""
    resolved = bounds if bounds is not None else agent.alpha_bounds
    if resolved is None:
        raise ValueError("export needs AlphaBounds: give `bounds` or build the agent with alpha_bounds")
    return resolved


def deployed_actor(agent: ExportableAgent, bounds: AlphaBounds | None = None) -> DeployedAlphaPolicy:
    """A detached copy of the agent's deterministic actor mapping raw state -> alpha_dot [unit/s].

    bounds: the alpha_dot range to rescale to; defaults to the agent's own alpha_bounds.
    """
    bounds = _export_bounds(agent, bounds)
    scale, offset = action_scale_offset(bounds.alpha_dot_min, bounds.alpha_dot_max)
    module = DeployedAlphaPolicy(
        copy.deepcopy(agent.normaliser), copy.deepcopy(agent.actor.trunk),
        copy.deepcopy(agent.actor.mean_head), scale, offset,
    ).eval()
    for p in module.parameters():
        p.requires_grad_(False)  # inference only: no autograd graph on the robot
    return module


def export_actor(agent: ExportableAgent, bounds: AlphaBounds | None = None) -> bytes:
    """The bytes of a .pt2 archive: the deterministic actor as a torch.export program, raw states (B, 9) ->
    alpha_dot (B, 1) [unit/s] for any batch size B, with META_FILE beside it.

    bounds: the alpha_dot range to rescale to; defaults to the agent's own alpha_bounds.
    """
    bounds = _export_bounds(agent, bounds)
    module = deployed_actor(agent, bounds)
    meta = {
        "format": ACTOR_FORMAT,
        "state_fields": list(STATE_FIELDS) if agent.obs_dim == len(STATE_FIELDS) else None,
        "normalisation": None if agent.normalisation is None else agent.normalisation.to_dict(),
        "alpha_bounds": bounds.to_dict(),
        "n_updates": agent.n_updates,
        "input": f"float32 (B, {agent.obs_dim}), raw units",
        "output": "alpha_dot float32 (B, 1)",
    }
    example = torch.zeros(_EXAMPLE_BATCH, agent.obs_dim)
    # The batch dimension is symbolic, so one program serves a single state (1, 9) and a batch alike.
    program = torch.export.export(module, (example,), dynamic_shapes={"state": {0: torch.export.Dim("batch")}})
    buffer = io.BytesIO()
    torch.export.save(program, buffer, extra_files={META_FILE: json.dumps(meta)})
    return buffer.getvalue()


def load_actor(blob: bytes) -> tuple[nn.Module, dict[str, Any]]:
    """The exported actor as a callable module and its meta dict (what a robot would do, plus the metadata).
    torch.export.load unpickles: only for archives this project wrote, never for bytes of unknown origin."""
    extra = {META_FILE: ""}
    program = torch.export.load(io.BytesIO(blob), extra_files=extra)
    return program.module(), json.loads(extra[META_FILE])
