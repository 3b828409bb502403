"""Planar angles: the one wrap to [-pi, pi) every layer uses (control, rl)."""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(theta: float | np.ndarray) -> float | np.ndarray:
    """Angle wrapped to [-pi, pi) [rad]; a float gives a numpy float64, an array an array."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def wrap_angle_float(theta: float) -> float:
    """wrap_angle of one float, as a float [rad]: the same arithmetic in plain floats (bit-identical, a tenth of
    the time: for per-step callers such as the odometry's ticks)."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi
