"""Capture point and support polygon geometry (world frame, horizontal plane, metres)."""

from __future__ import annotations

import math

import numpy as np

from hybrid_cola.types import GRAVITY_MPS2


def lipm_omega_per_s(com_height_m: float) -> float:
    """Natural frequency sqrt(g / h) (1/s) of the linear inverted pendulum of CoM height h (m, > 0)."""
    if not (math.isfinite(com_height_m) and com_height_m > 0.0):
        raise ValueError(f"com_height_m must be finite and > 0, got {com_height_m}")
    return math.sqrt(GRAVITY_MPS2 / com_height_m)


def capture_point_xy(com_pos_m: np.ndarray, com_vel_mps: np.ndarray, omega_per_s: float) -> np.ndarray:
    """Instantaneous capture point (divergent component of motion) xi = c + dc / omega, shape (2,)."""
    return np.asarray(com_pos_m, dtype=float)[:2] + np.asarray(com_vel_mps, dtype=float)[:2] / omega_per_s


def foot_corners_xy(T_world_foot: np.ndarray, half_length_m: float, half_width_m: float) -> np.ndarray:
    """The 4 corners (4, 2) of a foot rectangle centred on the foot frame, along its x / y axes."""
    T = np.asarray(T_world_foot, dtype=float)
    local = np.array([[half_length_m, half_width_m], [half_length_m, -half_width_m],
                      [-half_length_m, -half_width_m], [-half_length_m, half_width_m]])
    return T[:2, 3] + local @ T[:2, :2].T


def convex_hull_xy(points: np.ndarray) -> np.ndarray:
    """Convex hull (K, 2) of points (N, 2), counter-clockwise, without collinear points (monotone chain)."""
    pts = sorted({(float(x), float(y)) for x, y in np.asarray(points, dtype=float)})
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def depth_inside_m(point_xy: np.ndarray, hull_ccw: np.ndarray) -> float:
    """Signed distance (m) of a point to the boundary of a convex CCW polygon (K >= 3, (K, 2)):
    positive inside (the distance to the nearest edge line), negative outside (minus the largest
    distance outside an edge line; exact outside edges, a lower bound of the distance near corners)."""
    p = np.asarray(point_xy, dtype=float)
    a = hull_ccw
    b = np.roll(hull_ccw, -1, axis=0)
    edge = b - a
    length = np.linalg.norm(edge, axis=1)
    inward = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / length[:, None]  # left normal of a CCW edge
    return float(np.min(np.einsum("ij,ij->i", p - a, inward)))


def closest_point_in_polygon_xy(point_xy: np.ndarray, hull_ccw: np.ndarray) -> np.ndarray:
    """The point (2,) of a convex CCW polygon (K >= 3, (K, 2)) nearest `point_xy` (itself when inside)."""
    p = np.asarray(point_xy, dtype=float)
    if depth_inside_m(p, hull_ccw) >= 0.0:
        return p.copy()
    a = np.asarray(hull_ccw, dtype=float)
    edge = np.roll(a, -1, axis=0) - a
    s = np.clip(np.einsum("ij,ij->i", p - a, edge) / np.einsum("ij,ij->i", edge, edge), 0.0, 1.0)
    candidates = a + s[:, None] * edge
    return candidates[int(np.argmin(np.linalg.norm(candidates - p, axis=1)))]


def double_support_hull_xy(T_world_left: np.ndarray, T_world_right: np.ndarray, half_length_m: float,
                           half_width_m: float) -> np.ndarray:
    """Convex hull (K, 2) of both foot rectangles."""
    corners = np.vstack([foot_corners_xy(T_world_left, half_length_m, half_width_m),
                         foot_corners_xy(T_world_right, half_length_m, half_width_m)])
    return convex_hull_xy(corners)
