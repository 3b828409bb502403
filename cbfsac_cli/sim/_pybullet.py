"""PyBullet, imported without its C-level "pybullet build time" banner on stdout (it would corrupt --json)."""

from __future__ import annotations

import os
import sys


def _import_quietly():  # noqa: ANN202 - the pybullet module
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        import pybullet

        return pybullet
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


p = _import_quietly()
