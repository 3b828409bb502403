"""How episode workers start, in a module light enough to import before anything else (no numpy, no torch).

Workers fork from a fork server where the platform has one: a clean interpreter (no PyBullet client, store
handle or torch thread pool inherited) that imports the episode code once, so each worker is ready in
milliseconds. Spawned workers each imported it themselves (2.3 s) and re-ran the CLI's main module (1 s), which
made `collect --workers 2` slower than one worker on 8 episodes. `prepare_workers` starts the server at once,
in the background, so its imports overlap the command's own.
"""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing.context import BaseContext

#: What the fork server imports once for every worker (torch and runtime.pool, Ctrl-C held off meanwhile).
PRELOAD = ["cbfsac_cli.runtime.worker_preload"]


def worker_context() -> BaseContext:
    """The multiprocessing context workers start from: the fork server, else spawn (never a bare fork)."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


def prepare_workers() -> None:
    """Start the fork server now (idempotent); it imports PRELOAD while the caller goes on."""
    if "forkserver" in mp.get_all_start_methods():
        worker_context()
        from multiprocessing import forkserver

        forkserver.ensure_running()
