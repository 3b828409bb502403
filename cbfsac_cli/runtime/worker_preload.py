"""What the workers' fork server imports once (runtime.worker_start.PRELOAD), with Ctrl-C held off meanwhile.

The server shares the terminal's process group, so a Ctrl-C while it imports torch reached it too and printed
its own KeyboardInterrupt traceback beside the command's. The command reports the interrupt; the server, left
without its client, exits by itself. SIGINT is restored afterwards, so forked workers stop on Ctrl-C as before.
"""

from __future__ import annotations

import signal

_previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # held by worker_start while this server started
try:
    import torch  # noqa: F401 - imported for the workers

    import cbfsac_cli.runtime.pool  # noqa: F401
finally:
    signal.signal(signal.SIGINT, _previous)
