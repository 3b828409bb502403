"""The experience store (SQLAlchemy 2 + Alembic): runs, world sets, episodes, replay tuples, policies.

I/O module: every function takes an Engine (`make_engine(url)` / `open_store(url)`) and plain numpy arrays,
dicts or small dataclasses, and returns the same; ORM rows never leave this package.
"""

# The names the store checks and the columns it is laid out by: re-exported from their one home, cbfsac_cli.modes.
from cbfsac_cli.modes import CBF_MODES, CONTROLLERS, NEXT_STATE_FIELDS, OUTCOMES, STATE_FIELDS, TRACE_FIELDS
from cbfsac_cli.store.engine import make_engine, read_scope, write_scope
from cbfsac_cli.store.episodes import (
    EpisodeKey,
    episodes_frame,
    finished_keys,
    load_trace,
    record_episode,
)
from cbfsac_cli.store.policies import PolicyMeta, latest_policy, list_policies, load_policy, save_policy
from cbfsac_cli.store.replay import (
    EpisodeTransitions,
    count_transitions,
    episode_transitions,
    evict_older_than_newest,
    insert_episode_transitions,
    max_transition_id,
    transitions_since,
)
from cbfsac_cli.store.runs import (
    RUN_STATUSES,
    RunInfo,
    claim_run,
    end_run,
    find_run,
    list_runs,
    reap_crashed,
    start_run,
)
from cbfsac_cli.store.schema import (
    check_at_head,
    current_revision,
    head_revision,
    migrations_dir,
    open_store,
    upgrade,
)
from cbfsac_cli.store.stats import StoreStats, store_stats
from cbfsac_cli.store.worlds import (
    SPLITS,
    delete_world_set,
    load_world_set,
    save_world_set,
    world_sets,
    world_splits,
)

__all__ = [
    "CBF_MODES",
    "CONTROLLERS",
    "NEXT_STATE_FIELDS",
    "OUTCOMES",
    "RUN_STATUSES",
    "SPLITS",
    "STATE_FIELDS",
    "TRACE_FIELDS",
    "EpisodeKey",
    "EpisodeTransitions",
    "PolicyMeta",
    "RunInfo",
    "StoreStats",
    "check_at_head",
    "count_transitions",
    "current_revision",
    "delete_world_set",
    "claim_run",
    "end_run",
    "reap_crashed",
    "episode_transitions",
    "episodes_frame",
    "evict_older_than_newest",
    "find_run",
    "finished_keys",
    "head_revision",
    "insert_episode_transitions",
    "latest_policy",
    "list_policies",
    "list_runs",
    "load_policy",
    "load_trace",
    "load_world_set",
    "make_engine",
    "max_transition_id",
    "migrations_dir",
    "open_store",
    "read_scope",
    "record_episode",
    "save_policy",
    "save_world_set",
    "start_run",
    "store_stats",
    "transitions_since",
    "upgrade",
    "world_sets",
    "world_splits",
    "write_scope",
]
