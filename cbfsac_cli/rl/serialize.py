"""Policy bytes: the full training checkpoint, and a TorchScript actor for deployment. Bytes only, no files.

* `checkpoint_to_bytes` / `checkpoint_from_bytes`: torch.save of a plain dict (tensors, numbers, strings),
  loaded with weights_only=True so a blob from the store can never run code.
* `export_actor_torchscript`: raw 9-dim state (physical units) -> alpha_dot (physical units), deterministic
  tanh(mean), normalisation and rescaling baked in. A robot needs only torch: `torch.jit.load(io.BytesIO(b))`.
  The archive also holds `extra/meta.json` (state fields, normalisation, alpha bounds, format).
"""

from __future__ import annotations

import copy
import io
import json
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from cbfsac_cli.errors import PolicyBlobError
from cbfsac_cli.rl.alpha_update import AlphaBounds, action_scale_offset
from cbfsac_cli.rl.state import STATE_FIELDS, StateNormaliser

if TYPE_CHECKING:
    from cbfsac_cli.rl.sac import SACAgent

CHECKPOINT_FORMAT: str = "cbfsac-sac-checkpoint/1"
ACTOR_FORMAT: str = "cbfsac-alpha-actor/1"
META_FILE: str = "meta.json"


@contextmanager
def _torchscript_is_what_we_ship() -> Iterator[None]:
    """Silence torch 2.13's DeprecationWarning for torch.jit (scoped): TorchScript is still what a robot
    loads with torch alone; torch.export (.pt2) would be the replacement if the robot side moves."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r".*torch\.jit\..* is deprecated", DeprecationWarning)
        yield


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
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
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


class DeployedAlphaPolicy(nn.Module):
    """alpha_dot = scale * tanh(mean(normalise(s))) + offset, for s raw (9,) or (B, 9)."""

    def __init__(self, normaliser: StateNormaliser, trunk: nn.Sequential, mean_head: nn.Linear,
                 scale: float, offset: float) -> None:
        super().__init__()
        self.normaliser, self.trunk, self.mean_head = normaliser, trunk, mean_head
        self.scale, self.offset = scale, offset

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        unit_action = torch.tanh(self.mean_head(self.trunk(self.normaliser(state))))
        return unit_action * self.scale + self.offset


def export_actor_torchscript(agent: SACAgent, bounds: AlphaBounds | None = None) -> bytes:
    """TorchScript bytes of the agent's deterministic actor mapping raw state -> alpha_dot [unit/s].

    bounds: the alpha_dot range to rescale to; defaults to the agent's own alpha_bounds.
    """
    bounds = bounds if bounds is not None else agent.alpha_bounds
    if bounds is None:
        raise ValueError("export needs AlphaBounds: give `bounds` or build the agent with alpha_bounds")
    scale, offset = action_scale_offset(bounds.alpha_dot_min, bounds.alpha_dot_max)
    module = DeployedAlphaPolicy(
        copy.deepcopy(agent.normaliser), copy.deepcopy(agent.actor.trunk),
        copy.deepcopy(agent.actor.mean_head), scale, offset,
    ).eval()
    for p in module.parameters():
        p.requires_grad_(False)  # inference only: no autograd graph on the robot
    meta = {
        "format": ACTOR_FORMAT,
        "state_fields": list(STATE_FIELDS) if agent.obs_dim == len(STATE_FIELDS) else None,
        "normalisation": None if agent.normalisation is None else agent.normalisation.to_dict(),
        "alpha_bounds": bounds.to_dict(),
        "n_updates": agent.n_updates,
    }
    buffer = io.BytesIO()
    with _torchscript_is_what_we_ship():
        torch.jit.save(torch.jit.script(module), buffer, _extra_files={META_FILE: json.dumps(meta)})
    return buffer.getvalue()


def load_actor_torchscript(blob: bytes) -> tuple[torch.jit.ScriptModule, dict[str, Any]]:
    """The exported module and its meta dict (what a robot would do, plus reading the metadata)."""
    extra = {META_FILE: ""}
    with _torchscript_is_what_we_ship():
        module = torch.jit.load(io.BytesIO(blob), map_location="cpu", _extra_files=extra)
    return module, json.loads(extra[META_FILE])
