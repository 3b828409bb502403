"""Runs know their owner (host, pid) so a dead one shows as crashed and a resume can take a lease; an episode's
identity inside its run is unique.

Revision ID: 0002
Revises: 0001
Created: 2026-12-17

Episodes stored twice under one identity (two `eval --resume` of one run at once did that: 8 keys twice in a
12-episode run) are reduced to the first one stored before the unique key is created: the copies are the same
job run again, and the run's tables count each job once.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_IDENTITY = ("run_id", "world_set", "world_id", "controller", "cbf_mode", "robot", "trial")


def upgrade() -> None:
    with op.batch_alter_table("runs") as batch:
        batch.add_column(sa.Column("owner_host", sa.String(length=255), nullable=True))
        batch.add_column(sa.Column("owner_pid", sa.Integer(), nullable=True))
    keys = ", ".join(f"COALESCE({c}, '')" if c == "robot" else c for c in _IDENTITY)
    # transitions and traces of the copies go with them (ON DELETE CASCADE; explicit for backends without it)
    copies = f"SELECT id FROM episodes WHERE id NOT IN (SELECT MIN(id) FROM episodes GROUP BY {keys})"
    op.execute(f"DELETE FROM transitions WHERE episode_id IN ({copies})")
    op.execute(f"DELETE FROM episode_traces WHERE episode_id IN ({copies})")
    op.execute(f"DELETE FROM episodes WHERE id IN ({copies})")
    with op.batch_alter_table("episodes") as batch:
        batch.create_unique_constraint("uq_episodes_identity", list(_IDENTITY))


def downgrade() -> None:
    with op.batch_alter_table("episodes") as batch:
        batch.drop_constraint("uq_episodes_identity", type_="unique")
    with op.batch_alter_table("runs") as batch:
        batch.drop_column("owner_pid")
        batch.drop_column("owner_host")
