"""SQLAlchemy 2 declarative models of the experience store.

These classes describe the schema (for Alembic and for Core queries); their rows never leave `store/`.
Types stay portable across SQLite and PostgreSQL: LargeBinary for blobs, JSON for free-form dicts, Float
(8-byte REAL / double precision) for every physical quantity. Units are in the column comments.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

# The state's columns are named as modes.STATE_FIELDS (s_t) and NEXT_STATE_FIELDS (s_{t+1}); re-exported here for
# the modules that build queries from them.
from cbfsac_cli.modes import CBF_MODES, CONTROLLERS, OUTCOMES
from cbfsac_cli.modes import NEXT_STATE_FIELDS as NEXT_STATE_FIELDS
from cbfsac_cli.modes import STATE_FIELDS as STATE_FIELDS

# SQLite only aliases the rowid (fast, monotone ids) for a column typed exactly INTEGER PRIMARY KEY;
# elsewhere a 64-bit key leaves room for billions of transitions.
BigId = BigInteger().with_variant(Integer(), "sqlite")


class Base(DeclarativeBase):
    """Declarative base; `Base.metadata` is Alembic's target metadata."""


class Run(Base):
    """One invocation of a command that wrote to the store (collect, train, eval, import...)."""

    __tablename__ = "runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    command: Mapped[str] = mapped_column(Text)
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    version: Mapped[str] = mapped_column(String(64))
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    status: Mapped[str] = mapped_column(String(16))
    notes: Mapped[str | None] = mapped_column(Text, nullable=True)
    owner_host: Mapped[str | None] = mapped_column(String(255), nullable=True, doc="host of the process running it")
    owner_pid: Mapped[int | None] = mapped_column(Integer, nullable=True, doc="its process id")
    alpha: Mapped[str | None] = mapped_column(String(32), nullable=True,
                                              doc='an eval run\'s alpha: the constant ("1.5") or the source ("none", '
                                              '"schedule", "sac v3"); NULL for several rows or another kind')


class WorldRow(Base):
    """One world of a named set, stored whole so that a store is self-contained."""

    __tablename__ = "worlds"
    __table_args__ = (UniqueConstraint("set_name", "world_id", name="uq_worlds_set_world"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    set_name: Mapped[str] = mapped_column(String(64))
    world_id: Mapped[int] = mapped_column(Integer)
    rows: Mapped[int] = mapped_column(Integer, doc="grid rows [cells]")
    cols: Mapped[int] = mapped_column(Integer, doc="grid columns [cells]")
    grid: Mapped[bytes] = mapped_column(LargeBinary, doc="uint8 (rows, cols), C order")
    cspace: Mapped[bytes] = mapped_column(LargeBinary, doc="uint8 (rows, cols), C order")
    path: Mapped[bytes] = mapped_column(LargeBinary, doc="int16 (n, 2) (row, col) cells, C order")
    distance_to_closest_obstacle: Mapped[float | None] = mapped_column(Float, nullable=True)
    average_visibility: Mapped[float | None] = mapped_column(Float, nullable=True)
    dispersion: Mapped[float | None] = mapped_column(Float, nullable=True)
    characteristic_dimension: Mapped[float | None] = mapped_column(Float, nullable=True)
    tortuosity: Mapped[float | None] = mapped_column(Float, nullable=True)
    fill: Mapped[float | None] = mapped_column(Float, nullable=True)
    smoothing: Mapped[int | None] = mapped_column(Integer, nullable=True)
    split: Mapped[str | None] = mapped_column(String(16), nullable=True, doc="train | test | NULL")


class Episode(Base):
    """One navigation episode: its identity, outcome and summary metrics."""

    __tablename__ = "episodes"
    __table_args__ = (
        Index("ix_episodes_run_id", "run_id"),
        # an episode's identity inside its run (runtime.execution.pool.Job.key): two writers cannot store one job twice
        UniqueConstraint("run_id", "world_set", "world_id", "controller", "cbf_mode", "robot", "trial",
                         name="uq_episodes_identity"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id"))
    world_set: Mapped[str] = mapped_column(String(64))
    world_id: Mapped[int] = mapped_column(Integer)
    controller: Mapped[str] = mapped_column(String(16), doc=" | ".join(CONTROLLERS))
    cbf_mode: Mapped[str] = mapped_column(String(16), doc=" | ".join(CBF_MODES))
    robot: Mapped[str | None] = mapped_column(String(64), nullable=True, doc="robot profile name")
    seed: Mapped[int | None] = mapped_column(Integer, nullable=True)
    trial: Mapped[int] = mapped_column(Integer, doc="trial index within (world, config), from 0")
    policy_version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    outcome: Mapped[str] = mapped_column(String(16), doc=" | ".join(OUTCOMES))
    steps: Mapped[int | None] = mapped_column(Integer, nullable=True, doc="control cycles run")
    n_transitions: Mapped[int] = mapped_column(Integer, doc="transition rows recorded with it")
    sim_time: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[s]")
    path_length: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[m]")
    min_clearance: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[m]")
    barn_score: Mapped[float | None] = mapped_column(Float, nullable=True)
    interventions: Mapped[int | None] = mapped_column(Integer, nullable=True, doc="filter changed u")
    infeasible: Mapped[int | None] = mapped_column(Integer, nullable=True, doc="infeasible solves")
    solve_ms_median: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[ms]")
    solve_ms_p99: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[ms]")
    solve_ms_max: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[ms]")
    wall_time: Mapped[float | None] = mapped_column(Float, nullable=True, doc="[s]")
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    extra: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class EpisodeTrace(Base):
    """Per-step trace of one episode as one npz blob (t, x, y, theta, v, omega, alpha, h, d_o ...)."""

    __tablename__ = "episode_traces"

    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id", ondelete="CASCADE"), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary, doc="numpy .npz of 1-D arrays, SI units")


class Transition(Base):
    """One tuple zeta_t = (s_t, a_t, r_t, s_{t+1}, d_t) of the replay buffer D (Sec. V-C).

    `id` grows monotonically (AUTOINCREMENT on SQLite: never reused), so the newest N_d tuples are the N_d
    largest ids. `done` is d_t: s_{t+1} is terminal (collision or goal); a timeout sets `truncated` instead.
    """

    __tablename__ = "transitions"
    __table_args__ = (
        Index("ix_transitions_episode_id", "episode_id"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True, autoincrement=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id", ondelete="CASCADE"))
    step: Mapped[int] = mapped_column(Integer, doc="control cycle index t within the episode")
    theta: Mapped[float] = mapped_column(Float, doc="heading [rad]")
    v: Mapped[float] = mapped_column(Float, doc="speed [m/s]")
    a: Mapped[float] = mapped_column(Float, doc="acceleration [m/s^2]")
    omega: Mapped[float] = mapped_column(Float, doc="yaw rate [rad/s]")
    d_o: Mapped[float] = mapped_column(Float, doc="distance to closest obstacle [m]")
    gamma_d: Mapped[float] = mapped_column(Float, doc="heading to closest obstacle [rad]")
    rho: Mapped[float] = mapped_column(Float, doc="trajectory progress t*/T_r [-]")
    alpha: Mapped[float] = mapped_column(Float, doc="ZCBF class-K gain [1/s]")
    h: Mapped[float] = mapped_column(Float, doc="ZCBF value h(x)")
    alpha_dot: Mapped[float] = mapped_column(Float, doc="action a_t = d alpha/dt [1/s^2]")
    reward: Mapped[float] = mapped_column(Float, doc="r_t")
    next_theta: Mapped[float] = mapped_column(Float)
    next_v: Mapped[float] = mapped_column(Float)
    next_a: Mapped[float] = mapped_column(Float)
    next_omega: Mapped[float] = mapped_column(Float)
    next_d_o: Mapped[float] = mapped_column(Float)
    next_gamma_d: Mapped[float] = mapped_column(Float)
    next_rho: Mapped[float] = mapped_column(Float)
    next_alpha: Mapped[float] = mapped_column(Float)
    next_h: Mapped[float] = mapped_column(Float)
    done: Mapped[bool] = mapped_column(Boolean, doc="d_t: s_{t+1} is terminal (collision or goal)")
    truncated: Mapped[bool] = mapped_column(Boolean, doc="episode cut by timeout (bootstrap)")
    action: Mapped[float | None] = mapped_column(
        Float, nullable=True, doc="the actor's unit action in [-1, 1] that alpha_dot was scaled from (NULL: stored "
        "before revision 0003)")


class Policy(Base):
    """One saved SAC policy; `version` 1, 2, ... grows with every save."""

    __tablename__ = "policies"
    __table_args__ = ({"sqlite_autoincrement": True},)

    version: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    parent_version: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    transitions_seen: Mapped[int] = mapped_column(BigInteger().with_variant(Integer(), "sqlite"))
    controller: Mapped[str | None] = mapped_column(String(16), nullable=True)
    weights: Mapped[bytes] = mapped_column(LargeBinary, doc="torch-serialised bytes, opaque here")
    metrics: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"), nullable=True)
