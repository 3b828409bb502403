"""How episode workers start, in a module light enough to import before anything else (no numpy, no torch).

Workers fork from a fork server where the platform has one: a clean interpreter (no PyBullet client, store
handle or torch thread pool inherited) that imports the episode code once, so each worker is ready in
milliseconds. Spawned workers each imported it themselves (2.3 s) and re-ran the CLI's main module (1 s), which
made `collect --workers 2` slower than one worker on 8 episodes. `prepare_workers` starts the server at once,
in the background, so its imports overlap the command's own.
"""

from __future__ import annotations

import multiprocessing as mp
import os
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


#: prctl's option that makes the kernel signal this process when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


#: The environment variable that tells the fork server which process started it (end_with_parent).
PARENT_ENV = "CBFSAC_FORK_SERVER_PARENT"


def killed_with_parent() -> None:
    """On Linux, have the kernel SIGKILL this process the moment its parent dies (kill -9 included: prctl
    PR_SET_PDEATHSIG); elsewhere, or where the call fails, nothing (the callers have their own fallbacks)."""
    import sys

    if not sys.platform.startswith("linux"):
        return
    import contextlib
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)


def end_with_parent() -> None:
    """The fork server ends with the command that started it: killed_with_parent, and at once if that command
    (PARENT_ENV names it) died before this ran; its preload imports take seconds, during which it outlived a
    killed command by 5-7 s. PARENT_ENV leaves the server's environment here, so no worker it forks inherits it.
    Without the kernel's signal the server notices its parent gone when the imports are done."""
    killed_with_parent()
    expected = os.environ.pop(PARENT_ENV, None)
    if expected is not None and expected != str(os.getppid()):
        os._exit(1)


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
        # The server checks that this process is still its parent (end_with_parent); set for its start only, so
        # no other child (or a server some child starts) inherits a pid that is not its parent's.
        os.environ[PARENT_ENV] = str(os.getpid())
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            forkserver.ensure_running()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
            os.environ.pop(PARENT_ENV, None)
