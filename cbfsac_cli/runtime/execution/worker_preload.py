"""What the workers' fork server imports once (runtime.execution.worker_start.PRELOAD), with Ctrl-C held off meanwhile.

The server shares the terminal's process group, so a Ctrl-C while it imports torch reached it too and printed
its own KeyboardInterrupt traceback beside the command's. The command reports the interrupt; the server, left
without its client, exits by itself. SIGINT is restored afterwards, so forked workers stop on Ctrl-C as before.
"""

from __future__ import annotations

import signal

from cbfsac_cli.runtime.execution.worker_start import end_with_parent, sigint_ignored

end_with_parent()  # before the imports: a command killed meanwhile takes the server with it
with sigint_ignored():
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # held by worker_start while this server started
    import torch  # noqa: F401 - imported for the workers

    import cbfsac_cli.runtime.execution.pool  # noqa: F401
