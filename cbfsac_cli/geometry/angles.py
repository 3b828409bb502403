"""Planar angles: the one wrap to [-pi, pi) every layer uses (control, rl)."""

from __future__ import annotations

import numpy as np


def wrap_angle(theta: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped to [-pi, pi) [rad]; a float gives a numpy float64, an array an array."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi
