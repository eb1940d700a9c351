"""Episode scores: the Table III metrics of a logged episode (docs/method.md), pure functions of its log.

Every metric takes per-sample arrays with time along axis 0 (T samples), and two optional ways to
leave samples out (e.g. the settling period): `start_index` drops samples [0, start_index), `mask`
(bool (T,)) keeps only samples where it is True; both may be combined. Invalid input (shape
mismatch, nothing left to average, NaN or inf) raises ValueError.

Episode logs (`summarise_episode`) are dicts of arrays sampled every dt_s from t = 0:
    vel_robot_xy_world_mps  (T, 2)  robot horizontal velocity, world frame (m/s)
    vel_ref_xy_world_mps    (T, 2)  reference (partner) horizontal velocity, world frame (m/s)
    yaw_rate_robot_radps    (T,)    robot yaw rate (rad/s)
    yaw_rate_ref_radps      (T,)    reference (partner) yaw rate (rad/s)
  optional, only for episodes with an object (present together or not at all for the heights):
    end_height_partner_m    (T,)    height of the partner's end of the object (m)
    end_height_robot_m      (T,)    height of the robot's end of the object (m)
    force_partner_xy_N      (T, 2)  horizontal force applied by the partner on the object (N)
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

LOG_REQUIRED_KEYS = ("vel_robot_xy_world_mps", "vel_ref_xy_world_mps", "yaw_rate_robot_radps", "yaw_rate_ref_radps")
LOG_HEIGHT_KEYS = ("end_height_partner_m", "end_height_robot_m")
LOG_FORCE_KEY = "force_partner_xy_N"
METRIC_NAMES = ("lin_vel_err_mps", "yaw_rate_err_radps", "height_err_m", "partner_force_N")
# Root height drift: windows of DRIFT_WINDOW_S, the first one starting DRIFT_SETTLE_S after t = 0.
DRIFT_SETTLE_S = 1.0
DRIFT_WINDOW_S = 1.0


def _as_samples(name: str, values: np.ndarray, trailing_shape: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 + len(trailing_shape) or array.shape[1:] != trailing_shape:
        expected = "(T, " + ", ".join(map(str, trailing_shape)) + ")" if trailing_shape else "(T,)"
        raise ValueError(f"{name} must have shape {expected}, got {array.shape}")
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or inf")
    return array


def _select(arrays: list[np.ndarray], start_index: int, mask: np.ndarray | None) -> list[np.ndarray]:
    """Check equal lengths, apply start_index and mask, refuse an empty selection."""
    n_samples = arrays[0].shape[0]
    if any(a.shape[0] != n_samples for a in arrays):
        raise ValueError(f"inputs have different lengths: {[a.shape[0] for a in arrays]}")
    if not (isinstance(start_index, (int, np.integer)) and 0 <= start_index):
        raise ValueError(f"start_index must be an int >= 0, got {start_index!r}")
    keep = np.arange(n_samples) >= start_index
    if mask is not None:
        mask = np.asarray(mask)
        if mask.dtype != bool or mask.shape != (n_samples,):
            raise ValueError(f"mask must be a bool array of shape ({n_samples},), got {mask.dtype} {mask.shape}")
        keep &= mask
    if not np.any(keep):
        raise ValueError(f"no samples left after start_index={start_index} and mask (T={n_samples})")
    return [a[keep] for a in arrays]


def lin_vel_err_mps(vel_robot_xy: np.ndarray, vel_ref_xy: np.ndarray, *,
                    start_index: int = 0, mask: np.ndarray | None = None) -> float:
    """Mean Euclidean norm of the horizontal velocity error (m/s); inputs (T, 2), same frame."""
    robot, ref = _select([_as_samples("vel_robot_xy", vel_robot_xy, (2,)),
                          _as_samples("vel_ref_xy", vel_ref_xy, (2,))], start_index, mask)
    return float(np.mean(np.linalg.norm(robot - ref, axis=1)))


def yaw_rate_err_radps(w_robot: np.ndarray, w_ref: np.ndarray, *,
                       start_index: int = 0, mask: np.ndarray | None = None) -> float:
    """Mean absolute yaw-rate error (rad/s); inputs (T,)."""
    robot, ref = _select([_as_samples("w_robot", w_robot, ()), _as_samples("w_ref", w_ref, ())],
                         start_index, mask)
    return float(np.mean(np.abs(robot - ref)))


def height_err_m(h_partner_end: np.ndarray, h_robot_end: np.ndarray, *,
                 start_index: int = 0, mask: np.ndarray | None = None) -> float:
    """Mean absolute height difference of the object's two ends (m); inputs (T,)."""
    partner, robot = _select([_as_samples("h_partner_end", h_partner_end, ()),
                              _as_samples("h_robot_end", h_robot_end, ())], start_index, mask)
    return float(np.mean(np.abs(partner - robot)))


def partner_force_N(force_xy: np.ndarray, *, start_index: int = 0, mask: np.ndarray | None = None) -> float:
    """Mean norm of the partner's horizontal force on the object (N); input (T, 2)."""
    (force,) = _select([_as_samples("force_xy", force_xy, (2,))], start_index, mask)
    return float(np.mean(np.linalg.norm(force, axis=1)))


def instantaneous_velocity_errors(log: dict[str, np.ndarray], skip_s: float, dt_s: float) -> dict[str, float]:
    """`lin_vel_err_inst_mps` and `yaw_rate_err_inst_radps`: the velocity errors of the raw samples
    (no gait-cycle averaging), samples with t < skip_s left out; log keys as `summarise_episode`."""
    start = math.ceil(skip_s / dt_s - 1e-9)
    return {
        "lin_vel_err_inst_mps": lin_vel_err_mps(log["vel_robot_xy_world_mps"], log["vel_ref_xy_world_mps"],
                                                start_index=start),
        "yaw_rate_err_inst_radps": yaw_rate_err_radps(log["yaw_rate_robot_radps"], log["yaw_rate_ref_radps"],
                                                      start_index=start),
    }


def summarise_episode(log: dict[str, np.ndarray], skip_s: float, dt_s: float) -> dict[str, float | None]:
    """The four Table III metrics of one logged episode (keys: METRIC_NAMES).

    log: arrays as listed in the module docstring, sample k taken at t = k * dt_s.
    skip_s: samples with t < skip_s (the settling period) are left out.
    height_err_m / partner_force_N are None when the log has no end-height / force keys.
    """
    if not is_finite_positive(dt_s):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
    if not is_finite_nonnegative(skip_s):
        raise ValueError(f"skip_s must be finite and >= 0, got {skip_s}")
    missing = [key for key in LOG_REQUIRED_KEYS if key not in log]
    if missing:
        raise ValueError(f"log is missing keys {missing}; required: {LOG_REQUIRED_KEYS}")
    heights_present = [key in log for key in LOG_HEIGHT_KEYS]
    if any(heights_present) and not all(heights_present):
        raise ValueError(f"log must hold both or none of {LOG_HEIGHT_KEYS}")
    start = math.ceil(skip_s / dt_s - 1e-9)
    summary: dict[str, float | None] = {
        "lin_vel_err_mps": lin_vel_err_mps(log["vel_robot_xy_world_mps"], log["vel_ref_xy_world_mps"],
                                           start_index=start),
        "yaw_rate_err_radps": yaw_rate_err_radps(log["yaw_rate_robot_radps"], log["yaw_rate_ref_radps"],
                                                 start_index=start),
        "height_err_m": None,
        "partner_force_N": None,
    }
    if all(heights_present):
        summary["height_err_m"] = height_err_m(log["end_height_partner_m"], log["end_height_robot_m"],
                                               start_index=start)
    if LOG_FORCE_KEY in log:
        summary["partner_force_N"] = partner_force_N(log[LOG_FORCE_KEY], start_index=start)
    return summary


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Causal moving average over `window` samples along axis 0 (shorter at the start)."""
    x = np.asarray(x, dtype=float)
    if window <= 1 or len(x) == 0:
        return x.copy()
    c = np.cumsum(x, axis=0)
    out = np.empty_like(x)
    out[:window] = c[:window] / np.arange(1, min(window, len(x)) + 1).reshape(-1, *([1] * (x.ndim - 1)))
    out[window:] = (c[window:] - c[:-window]) / window
    return out


def root_height_drift_m(root_height_m: np.ndarray, dt_s: float, settle_s: float = DRIFT_SETTLE_S,
                        window_s: float = DRIFT_WINDOW_S) -> float | None:
    """|mean root height over the last `window_s` - mean over [settle_s, settle_s + window_s)| (m).

    Args:
        root_height_m: pelvis height, shape (T,), m, sample k taken at t = k * dt_s.
        dt_s: sample period, s.

    Returns:
        The drift, or None when the log holds no more than (settle_s + window_s) / dt_s samples.
    """
    h_m = np.asarray(root_height_m, dtype=float).reshape(-1)
    if len(h_m) <= int((settle_s + window_s) / dt_s):
        return None
    start, k = int(settle_s / dt_s), int(window_s / dt_s)
    return float(abs(np.mean(h_m[-k:]) - np.mean(h_m[start:start + k])))


def gait_window_samples(velocity_window_s: float, log_dt_s: float) -> int:
    """The number of log samples (>= 1) of the gait-cycle window the velocities are averaged over."""
    return max(1, int(round(velocity_window_s / log_dt_s)))


def score(log: dict[str, np.ndarray], settle_s: float, log_dt_s: float,
          velocity_window_s: float) -> dict[str, float | None]:
    """Table III metrics of an episode log, velocities averaged over `velocity_window_s` (one gait
    cycle), plus the instantaneous velocity errors; samples before `settle_s` left out. None for
    every metric when the log has no sample after the settling period."""
    empty = {name: None for name in METRIC_NAMES}
    n = len(log.get("t_s", ()))
    start = int(np.ceil(settle_s / log_dt_s))
    if n <= start + 1:
        return empty
    window = gait_window_samples(velocity_window_s, log_dt_s)
    smoothed = dict(log)
    for key in ("vel_robot_xy_world_mps", "vel_ref_xy_world_mps", "yaw_rate_robot_radps", "yaw_rate_ref_radps"):
        smoothed[key] = moving_average(log[key], window)
    metrics = summarise_episode(smoothed, skip_s=settle_s, dt_s=log_dt_s)
    metrics.update(instantaneous_velocity_errors(log, skip_s=settle_s, dt_s=log_dt_s))
    return metrics
