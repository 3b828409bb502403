"""Which stored policy a command acts with or trains: `latest` for a controller, or a version number checked against
it. The one place that resolves a policy spec (`eval --policy`, `collect --policy`, `train --policy`, `policy
export VERSION`), and the one wording of its errors.

A policy belongs to the controller it was trained for: its alpha bounds, state normalisation and replay window are
that controller's. A version recorded without a controller counts as the MPC's (the store's first controller).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

from sqlalchemy.engine import Engine

from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import ControllerName
from cbfsac_cli.store import policies

if TYPE_CHECKING:  # torch: only where an agent is built from the weights
    from cbfsac_cli.rl.sac import SACAgent

#: The spec of the newest version (for a controller).
LATEST = "latest"


def policy_controller(meta: policies.PolicyMeta) -> str:
    """The controller a stored policy was trained for (its alpha bounds depend on it)."""
    return meta.controller or ControllerName.mpc.value


def has_policy(engine: Engine, controller: str) -> bool:
    """Whether the store holds a policy trained for `controller` (so that `latest` for it resolves)."""
    return policies.latest_policy(engine, controller=controller) is not None


def parse_version(spec: int | str | None, option: str = "policy") -> int | Literal["latest"]:
    """`latest` (also None) or a version number; UsageError naming `option` for anything else."""
    if spec is None or spec == LATEST:
        return LATEST
    try:
        return int(spec)
    except ValueError:
        raise UsageError(f"{option} must be 'latest' or a version number, not {spec!r}") from None


def check_controller(version: int, meta: policies.PolicyMeta, controller: str, *, unrecorded_ok: bool = False
                     ) -> None:
    """UsageError when policy `version` was trained for another controller than `controller`. unrecorded_ok: a
    version recorded without a controller passes (acting: its bounds travel with its weights); otherwise it
    counts as the MPC's."""
    if unrecorded_ok and meta.controller is None:
        return
    if policy_controller(meta) != controller:
        raise UsageError(f"policy {version} was trained for {meta.controller}, not {controller}")


def _load(engine: Engine, wanted: int | Literal["latest"], controller: str | None
          ) -> tuple[int, bytes, policies.PolicyMeta]:
    """The stored (version, readable weights, meta): the newest for `controller` (any without one), or a number
    (whose error, when the store lacks it, names no controller: the number is what is missing)."""
    return policies.load_readable_policy(engine, wanted, controller=controller if wanted == LATEST else None)


def resolve(engine: Engine, spec: int | str | None, controller: str, *, option: str = "policy",
            unrecorded_ok: bool = False) -> tuple[int, bytes, policies.PolicyMeta]:
    """(version, weights, meta) of the policy `spec` names for `controller`: `latest` (or None) is its newest, a
    number must have been trained for it (check_controller). UsageError when the store holds none for it;
    PolicyBlobError when the weights do not decode (before any episode starts)."""
    wanted = parse_version(spec, option)
    if wanted == LATEST and not has_policy(engine, controller):
        raise UsageError(f"the store holds no {controller} policy yet: train one with "
                         f"`cbfsac collect --controller {controller}`")
    number, blob, meta = _load(engine, wanted, controller)
    check_controller(number, meta, controller, unrecorded_ok=unrecorded_ok)
    return number, blob, meta


def load_agent(engine: Engine, spec: int | str | None, controller: str | None = None, for_training: bool = False
               ) -> tuple[int, SACAgent, policies.PolicyMeta]:
    """(version, agent, meta) of `latest` (for `controller` when given: the store's error when it has none) or a
    version number, which with `controller` must have been trained for it. for_training: refuse a superseded
    version, which keeps only what acting needs."""
    from cbfsac_cli.rl.sac import SACAgent

    number, blob, meta = _load(engine, parse_version(spec), controller)
    agent = SACAgent.from_bytes(blob)
    if for_training and not agent.trainable:
        raise UsageError(f"policy version {number} was superseded and keeps only its actor (full training state "
                         f"stays with the newest version of a lineage): continue from `latest` or a newer version")
    if controller is not None:
        check_controller(number, meta, controller)
    return number, agent, meta
