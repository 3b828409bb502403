"""Initial schema: runs, worlds, episodes, episode_traces, transitions, policies.

Revision ID: 0001
Revises:
Created: 2026-12-13

Frozen copy of the schema at this revision: a migration never imports the live models, which move on.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# The paper's state s_t (Sec. V-C), as of this revision.
_STATE = ("theta", "v", "a", "omega", "d_o", "gamma_d", "rho", "alpha", "h")
_BIG_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
_METRICS = (
    "distance_to_closest_obstacle",
    "average_visibility",
    "dispersion",
    "characteristic_dimension",
    "tortuosity",
)


def _real(name: str) -> sa.Column:
    """A nullable 8-byte REAL column."""
    return sa.Column(name, sa.Float(), nullable=True)


def _create_runs() -> None:
    """runs: one row per command that wrote to the store."""
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=32), nullable=False),
        sa.Column("command", sa.Text(), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("version", sa.String(length=64), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("notes", sa.Text(), nullable=True),
        sa.PrimaryKeyConstraint("id"),
    )


def _create_worlds() -> None:
    """worlds: stored world sets (blobs + BARN metrics)."""
    op.create_table(
        "worlds",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("set_name", sa.String(length=64), nullable=False),
        sa.Column("world_id", sa.Integer(), nullable=False),
        sa.Column("rows", sa.Integer(), nullable=False),
        sa.Column("cols", sa.Integer(), nullable=False),
        sa.Column("grid", sa.LargeBinary(), nullable=False),
        sa.Column("cspace", sa.LargeBinary(), nullable=False),
        sa.Column("path", sa.LargeBinary(), nullable=False),
        *[_real(name) for name in _METRICS],
        _real("fill"),
        sa.Column("smoothing", sa.Integer(), nullable=True),
        sa.Column("split", sa.String(length=16), nullable=True),
        sa.PrimaryKeyConstraint("id"),
        sa.UniqueConstraint("set_name", "world_id", name="uq_worlds_set_world"),
    )


def _create_episodes() -> None:
    """episodes and their per-step trace blobs."""
    op.create_table(
        "episodes",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("world_set", sa.String(length=64), nullable=False),
        sa.Column("world_id", sa.Integer(), nullable=False),
        sa.Column("controller", sa.String(length=16), nullable=False),
        sa.Column("cbf_mode", sa.String(length=16), nullable=False),
        sa.Column("robot", sa.String(length=64), nullable=True),
        sa.Column("seed", sa.Integer(), nullable=True),
        sa.Column("trial", sa.Integer(), nullable=False),
        sa.Column("policy_version", sa.Integer(), nullable=True),
        sa.Column("outcome", sa.String(length=16), nullable=False),
        sa.Column("steps", sa.Integer(), nullable=True),
        sa.Column("n_transitions", sa.Integer(), nullable=False),
        *[_real(name) for name in ("sim_time", "path_length", "min_clearance", "barn_score")],
        sa.Column("interventions", sa.Integer(), nullable=True),
        sa.Column("infeasible", sa.Integer(), nullable=True),
        *[_real(name) for name in ("solve_ms_median", "solve_ms_p99", "solve_ms_max", "wall_time")],
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("extra", sa.JSON(), nullable=True),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_episodes_run_id", "episodes", ["run_id"], unique=False)
    op.create_table(
        "episode_traces",
        sa.Column("episode_id", sa.Integer(), nullable=False),
        sa.Column("data", sa.LargeBinary(), nullable=False),
        sa.ForeignKeyConstraint(["episode_id"], ["episodes.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("episode_id"),
    )


def _create_transitions() -> None:
    """transitions: the replay tuples zeta_t (AUTOINCREMENT ids on SQLite)."""
    op.create_table(
        "transitions",
        sa.Column("id", _BIG_ID, autoincrement=True, nullable=False),
        sa.Column("episode_id", sa.Integer(), nullable=False),
        sa.Column("step", sa.Integer(), nullable=False),
        *[sa.Column(name, sa.Float(), nullable=False) for name in _STATE],
        sa.Column("alpha_dot", sa.Float(), nullable=False),
        sa.Column("reward", sa.Float(), nullable=False),
        *[sa.Column(f"next_{name}", sa.Float(), nullable=False) for name in _STATE],
        sa.Column("done", sa.Boolean(), nullable=False),
        sa.Column("truncated", sa.Boolean(), nullable=False),
        sa.ForeignKeyConstraint(["episode_id"], ["episodes.id"], ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id"),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_transitions_episode_id", "transitions", ["episode_id"], unique=False)


def _create_policies() -> None:
    """policies: versioned SAC weights."""
    op.create_table(
        "policies",
        sa.Column("version", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("parent_version", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("transitions_seen", _BIG_ID, nullable=False),
        sa.Column("controller", sa.String(length=16), nullable=True),
        sa.Column("weights", sa.LargeBinary(), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=True),
        sa.Column("run_id", sa.Integer(), nullable=True),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"]),
        sa.PrimaryKeyConstraint("version"),
        sqlite_autoincrement=True,
    )


def upgrade() -> None:
    """Create every table of the first schema."""
    _create_runs()
    _create_worlds()
    _create_episodes()
    _create_transitions()
    _create_policies()


def downgrade() -> None:
    """Drop every table, children first."""
    for table in ("policies", "transitions", "episode_traces", "episodes", "worlds", "runs"):
        op.drop_table(table)
