"""Scalar and 3-vector helpers for the 500 Hz loops (numpy's generic versions cost ~20-50 us each)."""

from __future__ import annotations

import numpy as np


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors, shape (3,)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def clamp(x: float, lo: float, hi: float) -> float:
    """min(max(x, lo), hi) for scalars."""
    return float(lo if x < lo else hi if x > hi else x)


def clip_array(x: np.ndarray, lo, hi) -> np.ndarray:
    """Element-wise min(max(x, lo), hi), as `np.clip` (same values, NaN propagates) without its
    dispatch overhead (~3 us against ~1 us on small arrays); lo, hi: scalars or arrays."""
    return np.minimum(np.maximum(x, lo), hi)


def yaw_rotation_2d(yaw_rad: float) -> np.ndarray:
    """2x2 rotation matrix R_world_heading about z by `yaw_rad`."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s], [s, c]])


def yaw_of(T: np.ndarray) -> float:
    """Heading (rad) of a pose or rotation T ((4, 4) or (3, 3)): the angle of its x axis about z."""
    return float(np.arctan2(T[1, 0], T[0, 0]))


def skew3(r: np.ndarray) -> np.ndarray:
    """(3, 3) cross-product matrix of r (3,): skew3(r) @ x = r x x."""
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
