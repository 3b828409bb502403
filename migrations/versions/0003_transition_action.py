"""Transitions keep the unit action the actor emitted, beside the alpha_dot it was scaled to.

Revision ID: 0003
Revises: 0002
Created: 2026-12-17

`transitions.action` is nullable: rows stored before this revision keep NULL (nothing is rewritten or lost), and
the learner trains on them by unscaling alpha_dot with the rates in force when they were collected (the acting
policy's recorded alpha bounds, or the collecting run's stored config for random actions).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("transitions") as batch:
        batch.add_column(sa.Column("action", sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("transitions") as batch:
        batch.drop_column("action")
