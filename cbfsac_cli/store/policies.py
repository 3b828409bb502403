"""Policy versions: serialised SAC weights (opaque bytes here) with their lineage and training metrics."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal

from sqlalchemy import Connection, Engine, Row, select, update

from cbfsac_cli.errors import UsageError
from cbfsac_cli.modes import ControllerName
from cbfsac_cli.store._json import jsonable
from cbfsac_cli.store.engine import retrying, write_once, write_scope
from cbfsac_cli.store.models import Policy
from cbfsac_cli.store.replay import count_transitions
from cbfsac_cli.store.runs import _utc

_P = Policy.__table__
_META_COLUMNS = [c for c in _P.c if c.name != "weights"]


@dataclass(frozen=True)
class PolicyMeta:
    """Everything about a policy version but its weights."""

    version: int
    parent_version: int | None
    created_at: datetime
    transitions_seen: int
    controller: str | None
    metrics: dict[str, Any] | None
    run_id: int | None


def _meta(row: Row[Any]) -> PolicyMeta:
    """A policies row (without weights) as PolicyMeta."""
    fields = dict(row._mapping)
    fields["created_at"] = _utc(fields["created_at"])
    return PolicyMeta(**fields)


def save_policy(
    engine: Engine,
    blob: bytes,
    parent: int | None,
    transitions_seen: int,
    controller: str | None,
    metrics: Mapping[str, Any] | None,
    run_id: int | None = None,
) -> int:
    """Store new weights; returns the new version (1, 2, ... never reused). `parent` must exist. Retried through
    a lost connection (store.engine.retrying) without writing twice: a retry first looks for the row an attempt
    may have committed before the connection went (its creation time is the attempt's own)."""
    values: dict[str, Any] = {"parent_version": parent, "created_at": datetime.now(UTC)}
    values |= {"transitions_seen": int(transitions_seen), "controller": controller, "run_id": run_id}
    values["weights"] = bytes(blob)
    values["metrics"] = None if metrics is None else jsonable(metrics)
    def write(conn: Connection, retried: bool) -> int:
        known = select(_P.c.version).where(_P.c.version == parent)
        if parent is not None and conn.execute(known).first() is None:
            raise UsageError(f"parent policy version {parent} does not exist")
        if retried:
            written = conn.execute(select(_P.c.version).where(_P.c.created_at == values["created_at"],
                                                              _P.c.transitions_seen == values["transitions_seen"])
                                   ).first()
            if written is not None:
                return int(written[0])
        return int(conn.execute(_P.insert().values(**values)).inserted_primary_key[0])

    return write_once(engine, write)


@retrying
def load_policy(
    engine: Engine, version: int | Literal["latest"] = "latest", *, controller: str | None = None
) -> tuple[int, bytes, PolicyMeta]:
    """(version, weights, meta) of `version`, or of the newest one (for `controller` when given).

    Raises UsageError when no such policy exists.
    """
    query = select(*_META_COLUMNS, _P.c.weights)
    if version == "latest":
        if controller is not None:
            query = query.where(_P.c.controller == controller)
        query = query.order_by(_P.c.version.desc()).limit(1)
    else:
        query = query.where(_P.c.version == int(version))
    with engine.connect() as conn:
        row = conn.execute(query).first()
    if row is None:
        raise _no_policy(engine, version, controller)
    fields = dict(row._mapping)
    weights = fields.pop("weights")
    if not weights:
        raise UsageError(f"policy version {fields['version']} was pruned (`cbfsac db prune`): its metadata is kept, "
                         "its weights are not; use a newer version")
    fields["created_at"] = _utc(fields["created_at"])
    return int(fields["version"]), bytes(weights), PolicyMeta(**fields)


@retrying
def load_readable_policy(
    engine: Engine, version: int | Literal["latest"] = "latest", *, controller: str | None = None
) -> tuple[int, bytes, PolicyMeta]:
    """`load_policy`, refusing weights that do not decode (PolicyBlobError naming the version, one line).

    For the process that hands a blob to workers: a bad one then fails once, before any episode starts.
    """
    from cbfsac_cli.rl.serialize import check_policy_blob  # torch: only where weights are decoded

    number, blob, meta = load_policy(engine, version, controller=controller)
    check_policy_blob(blob, number)
    return number, blob, meta


def _no_policy(engine: Engine, version: int | str, controller: str | None) -> UsageError:
    """The error for a policy the store lacks, with the command that gets one (in the order it works)."""
    with engine.connect() as conn:
        versions = list(conn.execute(select(_P.c.version).order_by(_P.c.version)).scalars())
    if version != "latest" and versions:
        held = f"version {versions[0]}" if len(versions) == 1 else f"versions {versions[0]} to {versions[-1]}"
        return UsageError(f"no policy {version} in the store (it holds {held}): `cbfsac policy list` shows them")
    which = f" for controller {controller!r}" if controller else ""
    name = controller or ControllerName.mpc.value
    train = f"`cbfsac train --controller {name}`"
    seen = count_transitions(engine, controller=name)
    if seen:  # experience is there already: a training round is enough
        return UsageError(f"no policy{which} in the store yet: {train} trains one from its {seen} transitions")
    # `train` alone fails on a store without transitions: the command that gets them comes first.
    return UsageError(f"no policy{which} in the store yet: `cbfsac collect --controller {name}` runs episodes and "
                      f"trains one ({train} needs its transitions first)")


@retrying
def replace_weights(engine: Engine, version: int, blob: bytes) -> None:
    """Store new weights for an existing version (a slimmer checkpoint of the same policy)."""
    with write_scope(engine) as conn:
        if conn.execute(update(_P).where(_P.c.version == int(version)).values(weights=bytes(blob))).rowcount == 0:
            raise UsageError(f"no policy {version} in the store")


@retrying
def list_policies(engine: Engine) -> list[PolicyMeta]:
    """Every version's metadata (no weights), oldest first."""
    with engine.connect() as conn:
        return [_meta(row) for row in conn.execute(select(*_META_COLUMNS).order_by(_P.c.version))]


@retrying
def latest_policy(engine: Engine, controller: str | None = None) -> PolicyMeta | None:
    """Metadata of the newest version (for `controller` when given), None when none was saved."""
    query = select(*_META_COLUMNS)
    if controller is not None:
        query = query.where(_P.c.controller == controller)
    with engine.connect() as conn:
        row = conn.execute(query.order_by(_P.c.version.desc()).limit(1)).first()
    return None if row is None else _meta(row)
