"""PyBullet, imported without the C-level "pybullet build time" banner it prints to stderr (noise before every
progress display); a failing import still raises as usual."""

from __future__ import annotations

import ctypes
import os
import sys


def _import_quietly():  # noqa: ANN202 - the pybullet module
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet

        return pybullet
    finally:
        # Flush C stdio so nothing buffered during the import reaches the restored stream.
        ctypes.CDLL(None).fflush(None)
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


p = _import_quietly()
