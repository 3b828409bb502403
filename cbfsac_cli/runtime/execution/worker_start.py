"""How episode workers start, in a module light enough to import before anything else (no numpy, no torch).

Workers fork from a fork server where the platform has one: a clean interpreter (no PyBullet client, store
handle or torch thread pool inherited) that imports the episode code once, so each worker is ready in
milliseconds. Spawned workers each imported it themselves (2.3 s) and re-ran the CLI's main module (1 s), which
made `collect --workers 2` slower than one worker on 8 episodes. `prepare_workers` starts the server at once,
in the background, so its imports overlap the command's own.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from multiprocessing.context import BaseContext

#: What the fork server imports once for every worker (torch and runtime.execution.pool, Ctrl-C held off meanwhile).
PRELOAD = ["cbfsac_cli.runtime.execution.worker_preload"]


def worker_context() -> BaseContext:
    """The multiprocessing context workers start from: the fork server, else spawn (never a bare fork)."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    return ctx


@contextmanager
def sigint_ignored() -> Iterator[None]:
    """Ctrl-C ignored while the block runs, then the previous handler again: for the set-up of the fork server and
    of each worker, which share the terminal's process group; the command reports the interrupt, and a process
    interrupted in an import printed its own traceback beside it. Running episodes stop on Ctrl-C as before."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def prepare_workers() -> None:
    """Start the fork server now (idempotent); it imports PRELOAD while the caller goes on."""
    if "forkserver" in mp.get_all_start_methods():
        worker_context()
        from multiprocessing import forkserver, resource_tracker

        # Ctrl-C is held (blocked, not lost) while the server starts: it inherits the mask through exec, so a
        # Ctrl-C cannot land in its interpreter's own start-up (a traceback from inside its imports, traced at
        # 0.3 s); its preload unblocks SIGINT once it ignores it. Here the held Ctrl-C arrives right after. The
        # resource tracker first: starting it unblocks SIGINT in this process, which would undo the hold.
        resource_tracker.ensure_running()
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            forkserver.ensure_running()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
