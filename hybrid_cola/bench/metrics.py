"""Suite metrics of an episode log besides Table III (disturbance responses, force estimation RMS,
root height drift) and the statistics of the summary rows.

Logs are dicts of arrays sampled every `log_dt_s` from t = 0 (`sim.episode.EpisodeSim.record`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from hybrid_cola.sim.scoring import DRIFT_SETTLE_S, _as_samples, root_height_drift_m

MOVE_SPEED_MPS = 0.05  # move_threshold_N: gait-averaged base speed that counts as moving
ROOT_HEIGHT_WINDOW_S = 2.0  # root_height_drop_m: mean over the last 2 s minus the mean before the force


def mean_ci95(values: np.ndarray) -> tuple[float, float]:
    """Sample mean and half-width of its 95 % confidence interval (Student t, n - 1 dof).

    values: (n,) finite samples (e.g. one metric over n episodes). With n = 1 the half-width is nan.
    """
    samples = _as_samples("values", values, ())
    mean = float(np.mean(samples))
    n = samples.size
    if n == 1:
        return mean, math.nan
    from scipy.stats import t as student_t  # scipy is a dependency of osqp and qpsolvers

    std_error = float(np.std(samples, ddof=1)) / math.sqrt(n)
    return mean, float(student_t.ppf(0.975, n - 1)) * std_error


def log_drift_m(log: Mapping[str, Any], log_dt_s: float) -> float | None:
    """`root_height_drift_m` of a log's root_height_m (None without one)."""
    if "root_height_m" in log:
        return root_height_drift_m(log["root_height_m"], log_dt_s)
    return None


def _force_magnitude_N(force_world_N: Any) -> np.ndarray:
    force = np.asarray(force_world_N, dtype=float)
    return np.linalg.norm(force.reshape(len(force), -1), axis=1)


def move_threshold_N(force_world_N: np.ndarray, base_speed_mps: np.ndarray,
                     speed_threshold_mps: float = MOVE_SPEED_MPS) -> float | None:
    """The disturbance force (N) at which the base first moves.

    Args:
        force_world_N: applied disturbance force, shape (T, 3), N.
        base_speed_mps: gait-averaged horizontal pelvis speed, shape (T,), m/s.
        speed_threshold_mps: speed that counts as moving.

    Returns:
        |force| at the first sample with a non-zero force and a speed above the threshold, or None
        if there is no such sample (the robot never moved while pushed).
    """
    magnitude_N = _force_magnitude_N(force_world_N)
    speed_mps = np.asarray(base_speed_mps, dtype=float).reshape(-1)
    if magnitude_N.shape != speed_mps.shape:
        raise ValueError(f"force_world_N and base_speed_mps have different lengths: {magnitude_N.shape} vs {speed_mps.shape}")
    moving = (magnitude_N > 0.0) & (speed_mps > speed_threshold_mps)
    return float(magnitude_N[np.argmax(moving)]) if moving.any() else None


def root_height_drop_m(t_s: np.ndarray, root_height_m: np.ndarray, force_world_N: np.ndarray,
                       window_s: float = ROOT_HEIGHT_WINDOW_S, settle_s: float = DRIFT_SETTLE_S) -> float | None:
    """Mean root height over the last `window_s` minus its mean before the force (m; < 0: it went down).

    Args:
        t_s: sample times, shape (T,), s, increasing.
        root_height_m: pelvis height, shape (T,), m.
        force_world_N: applied disturbance force, shape (T, 3), N; "before" = samples in
            [settle_s, first non-zero force) (all samples before the force if that is empty).
        window_s: length of the final window, s.

    Returns:
        The change, or None without a force, without a sample before it, or when the log ends less
        than `window_s` after the force came on (the last window would include unforced samples).
    """
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    h_m = np.asarray(root_height_m, dtype=float).reshape(-1)
    on = _force_magnitude_N(force_world_N) > 0.0
    if not on.any() or not (t_s.shape == h_m.shape == on.shape):
        return None
    t_on_s = t_s[np.argmax(on)]
    before = t_s < t_on_s
    if not before.any() or t_s[-1] - window_s < t_on_s:
        return None
    settled = before & (t_s >= t_s[0] + settle_s)
    before = settled if settled.any() else before
    last = t_s >= t_s[-1] - window_s
    return float(h_m[last].mean() - h_m[before].mean())


def displacement_along_force_m(base_pos_world_m: np.ndarray, force_world_N: np.ndarray) -> float | None:
    """Horizontal pelvis displacement along the horizontal force direction (m), force onset -> end.

    Args:
        base_pos_world_m: pelvis position, shape (T, 3), m.
        force_world_N: applied disturbance force, shape (T, 3), N; its direction is that of the sum
            of its horizontal parts over the samples where it is on.

    Returns:
        (p_xy[-1] - p_xy[first sample with force]) . u_xy, or None without a horizontal force.
    """
    force = np.asarray(force_world_N, dtype=float).reshape(-1, 3)
    pos = np.asarray(base_pos_world_m, dtype=float).reshape(-1, 3)
    on = np.linalg.norm(force, axis=1) > 0.0
    if not on.any() or len(pos) != len(force):
        return None
    direction = force[on, :2].sum(axis=0)
    norm = float(np.linalg.norm(direction))
    if norm < 1e-9:
        return None
    return float((pos[-1, :2] - pos[np.argmax(on), :2]) @ (direction / norm))


def mean_speed_under_force_mps(base_speed_mps: np.ndarray, force_world_N: np.ndarray) -> float | None:
    """Mean gait-averaged horizontal pelvis speed (m/s) over the samples where the force is on."""
    on = _force_magnitude_N(force_world_N) > 0.0
    speed_mps = np.asarray(base_speed_mps, dtype=float).reshape(-1)
    if not on.any() or speed_mps.shape != on.shape:
        return None
    return float(speed_mps[on].mean())


def rms_N(t_s: np.ndarray, error_N: np.ndarray, settle_s: float = DRIFT_SETTLE_S) -> float | None:
    """sqrt(mean ||error||^2) over the samples at t >= t_s[0] + settle_s; error (T,) or (T, k), N."""
    t_s = np.asarray(t_s, dtype=float).reshape(-1)
    error = np.asarray(error_N, dtype=float)
    error = error.reshape(len(error), -1)
    if len(error) != len(t_s):
        return None
    keep = (t_s >= t_s[0] + settle_s) & np.all(np.isfinite(error), axis=1) if len(t_s) else np.zeros(0, bool)
    if not keep.any():
        return None
    return float(np.sqrt(np.mean(np.sum(error[keep] ** 2, axis=1))))


def suite_episode_metrics(log: Mapping[str, Any]) -> dict[str, float | None]:
    """The log-derived metrics of one episode besides Table III (keys only where they apply).

    - with a non-zero `force_disturbance_world_N` (T, 3): move_threshold_N (needs base_speed_mps),
      root_height_drop_m (needs t_s, root_height_m), displacement_m (needs base_pos_world_m),
      mean_speed_mps (needs base_speed_mps);
    - with `force_estimate_error_N` (and t_s): force_estimation_rms_N.
    """
    out: dict[str, float | None] = {}
    force = log.get("force_disturbance_world_N")
    if force is not None and len(force) and bool(np.any(_force_magnitude_N(force) > 0.0)):
        if "base_speed_mps" in log:
            out["move_threshold_N"] = move_threshold_N(force, log["base_speed_mps"])
            out["mean_speed_mps"] = mean_speed_under_force_mps(log["base_speed_mps"], force)
        if "t_s" in log and "root_height_m" in log:
            out["root_height_drop_m"] = root_height_drop_m(log["t_s"], log["root_height_m"], force)
        if "base_pos_world_m" in log:
            out["displacement_m"] = displacement_along_force_m(log["base_pos_world_m"], force)
    if "force_estimate_error_N" in log and "t_s" in log:
        out["force_estimation_rms_N"] = rms_N(log["t_s"], log["force_estimate_error_N"])
    return out
