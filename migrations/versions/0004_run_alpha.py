"""A run says which alpha it ran with: runs.alpha, the constant ("1.5") or the source of the other modes ("none",
"schedule", "sac v3"), NULL for a run of several rows (a Table I matrix: each episode keeps its own in
episodes.extra) and for runs that are not evaluations.

Revision ID: 0004
Revises: 0003
Created: 2026-12-25

Existing eval runs are filled from what their notes held: a sweep's alpha, else the single row of the
signature (a constant row without --alpha ran the config's zcbf.<controller>.alpha_const, read from the run's
stored config). Nothing else is rewritten.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def _label(row: dict, config: dict) -> str | None:
    """The alpha label of one signature row {controller, cbf, alpha, policy_version, ...}."""
    cbf = row.get("cbf")
    if cbf == "const":
        alpha = row.get("alpha")
        if alpha is None:
            alpha = ((config.get("zcbf") or {}).get(row.get("controller")) or {}).get("alpha_const")
        return None if alpha is None else repr(float(alpha))
    if cbf == "sac":
        version = row.get("policy_version")
        return "sac" if version is None else f"sac v{version}"
    return cbf if cbf in ("none", "schedule") else None


def _backfill(notes: str | None, config: object) -> str | None:
    try:
        parsed = json.loads(notes or "{}")
    except json.JSONDecodeError:
        return None
    if not isinstance(parsed, dict):
        return None
    sweep = parsed.get("sweep")
    if isinstance(sweep, dict) and isinstance(sweep.get("alpha"), int | float):
        return repr(float(sweep["alpha"]))
    rows = (parsed.get("signature") or {}).get("rows") if isinstance(parsed.get("signature"), dict) else None
    if not (isinstance(rows, list) and len(rows) == 1 and isinstance(rows[0], dict)):
        return None
    if isinstance(config, str):
        config = json.loads(config)
    return _label(rows[0], config if isinstance(config, dict) else {})


def upgrade() -> None:
    # A plain ADD COLUMN (SQLite too): a batch copy of runs would drop the table its episodes reference.
    op.add_column("runs", sa.Column("alpha", sa.String(length=32), nullable=True))
    if op.get_context().as_sql:  # offline SQL (`alembic upgrade --sql`): there are no rows to read
        return
    conn = op.get_bind()
    runs = sa.table("runs", sa.column("id", sa.Integer), sa.column("kind", sa.String), sa.column("notes", sa.Text),
                    sa.column("config", sa.JSON), sa.column("alpha", sa.String))
    for run_id, notes, config in conn.execute(sa.select(runs.c.id, runs.c.notes, runs.c.config)
                                              .where(runs.c.kind == "eval")).all():
        label = _backfill(notes, config)
        if label is not None:
            conn.execute(runs.update().where(runs.c.id == run_id).values(alpha=label))


def downgrade() -> None:
    op.drop_column("runs", "alpha")  # SQLite >= 3.35 drops a column in place, as it added it
