"""Many collectors and one learner across processes that share nothing but the store's URL: four `collect
--updates-per-episode 0 --policy latest` and a `train --watch` on one PostgreSQL store (the session's throwaway
server). No transition is lost or stored twice, nobody deadlocks, the watcher counts every tuple, and the
collectors act with the versions the watcher publishes."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import pytest
from sqlalchemy import func, select

from cbfsac_cli.store import make_engine, open_store
from cbfsac_cli.store.models import Episode, Policy, Run, Transition

FAST = ["--set", "sac.batch_size=32", "--set", "episode.timeout_s=6.0", "--set", "sac.hidden=[32, 32]"]
COLLECTORS = 4
WORLDS = ["own:7,14,21", "own:28,35,42", "own:3,10,17", "own:24,31,38"]  # 3 episodes each, different worlds


def _cli(url: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "cbfsac_cli", "--db", url, *FAST, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.mark.timeout(480)
def test_four_collectors_and_a_watcher_share_one_postgresql_store(pg_url: str) -> None:
    engine = open_store(pg_url, create=True)
    watcher = _cli(pg_url, "train", "--controller", "pd", "--watch", "--every", "60", "--updates", "5", "--poll",
                   "0.2", "--seed", "0")
    collectors: list[subprocess.Popen[str]] = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the watcher's bookmark is set before any tuple lands
            with engine.connect() as conn:
                if conn.execute(select(func.count()).select_from(Run).where(Run.kind == "train")).scalar_one():
                    break
            time.sleep(0.2)
        collectors = [_cli(pg_url, "collect", "--controller", "pd", "--worlds", worlds, "--episodes-per-world", "1",
                           "--updates-per-episode", "0", "--policy", "latest", "--seed", str(k))
                      for k, worlds in enumerate(WORLDS)]
        outputs = [c.communicate(timeout=360) for c in collectors]
        for collector, (_, err) in zip(collectors, outputs, strict=True):
            assert collector.returncode == 0, err[-2000:]
            assert "Traceback" not in err
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the last tuples: one more round once N_r have landed
            with engine.connect() as conn:
                if conn.execute(select(func.count()).select_from(Policy)).scalar_one() >= 2:
                    break
            time.sleep(0.5)
    finally:
        watcher.send_signal(signal.SIGINT)
        w_out, w_err = watcher.communicate(timeout=150)
        for collector in collectors:
            if collector.poll() is None:
                collector.kill()
    assert watcher.returncode == 0 and "Traceback" not in w_err, w_err[-2000:]

    reported = [int(re.search(r"collected 3 episodes, (\d+) transitions", " ".join(out.split())).group(1))
                for out, _ in outputs]
    with make_engine(pg_url).connect() as conn:
        episodes = conn.execute(select(func.count()).select_from(Episode)).scalar_one()
        claimed = conn.execute(select(func.sum(Episode.n_transitions))).scalar_one()
        rows = conn.execute(select(func.count()).select_from(Transition)).scalar_one()
        distinct = conn.execute(select(func.count()).select_from(
            select(Transition.episode_id, Transition.step).distinct().subquery())).scalar_one()
        gaps = conn.execute(select(func.count()).select_from(Episode).where(Episode.n_transitions != select(
            func.max(Transition.step) + 1).where(Transition.episode_id == Episode.id).scalar_subquery())).scalar_one()
        acted = {v for (v,) in conn.execute(select(Episode.policy_version))}
        published = {v for (v,) in conn.execute(select(Policy.version))}
        seen = conn.execute(select(func.max(Policy.transitions_seen))).scalar_one()
    assert episodes == 3 * COLLECTORS
    assert rows == claimed == distinct == sum(reported)  # none lost, none stored twice
    assert gaps == 0  # every episode's steps are 0..n-1
    assert len(published) >= 2 and "policy v" in w_out
    assert acted & published, f"no collector acted with a version the watcher published ({acted}, {published})"
    assert seen <= rows
    print(f"\n{COLLECTORS} collectors: {episodes} episodes, {rows} transitions (reported {reported}), "
          f"{len(published)} versions published, collectors acted with {sorted(v for v in acted if v)}")
