"""How far the state estimate is from the simulator's truth: velocity, height, foot contact.

`EstimationMonitor.record` takes one sample per control tick (the estimate the controllers acted
on, and the truth of the same instant); `metrics(settle_s)` gives

- est_vel_rms_mps: RMS of |v_est - v_true| (3D pelvis velocity, world axes);
- est_height_err_m: RMS of the pelvis height error z_est - z_true (the filter's height is odometry);
- contact_mismatch: fraction of (tick, foot) samples where the estimated contact is not the true one;
- touchdown_delay_s, liftoff_delay_s: mean delay of the estimate's touchdowns / lift-offs after the
  true ones (negative: early), each true event matched to the nearest estimated event of the same
  foot within `event_window_s`; contact_events_missed: true events with no such match.
The true contact is a normal force above `contact_threshold_N` (the WBC's own touchdown threshold).
"""

from __future__ import annotations

import numpy as np

from hybrid_cola.robots.g1 import SIDES

ESTIMATION_METRIC_NAMES = ("est_vel_rms_mps", "est_height_err_m", "contact_mismatch", "touchdown_delay_s",
                           "liftoff_delay_s", "contact_events_missed")
EVENT_WINDOW_S = 0.1


def transitions(flags: np.ndarray, rising: bool) -> np.ndarray:
    """Indices i where flags (T,) bool changes to `rising` (False -> True when rising) at sample i."""
    f = np.asarray(flags, dtype=bool)
    changed = np.flatnonzero(f[1:] != f[:-1]) + 1
    return changed[f[changed] == rising]


def event_delays_s(t_s: np.ndarray, true_flags: np.ndarray, est_flags: np.ndarray, rising: bool,
                   window_s: float = EVENT_WINDOW_S) -> tuple[list[float], int]:
    """(delays (s) of the estimate's events after the matched true events, number unmatched).

    t_s: (T,) sample times; true_flags, est_flags: (T,) bool contact of one foot; rising: touchdowns
    (True) or lift-offs (False). Each true event is matched to the nearest estimated one within window_s.
    """
    t = np.asarray(t_s, dtype=float)
    true_t, est_t = t[transitions(true_flags, rising)], t[transitions(est_flags, rising)]
    delays, missed = [], 0
    for te in true_t:
        if est_t.size == 0:
            missed += 1
            continue
        j = int(np.argmin(np.abs(est_t - te)))
        if abs(est_t[j] - te) <= window_s + 1e-9:
            delays.append(float(est_t[j] - te))
        else:
            missed += 1
    return delays, missed


class EstimationMonitor:
    """Samples of estimate vs truth, one per control tick (see the module docstring)."""

    def __init__(self, contact_threshold_N: float, event_window_s: float = EVENT_WINDOW_S):
        self.contact_threshold_N = float(contact_threshold_N)
        self.event_window_s = float(event_window_s)
        self._t: list[float] = []
        self._v_err: list[np.ndarray] = []
        self._z_err: list[float] = []
        self._contact_true: list[list[bool]] = []
        self._contact_est: list[list[bool]] = []

    def record(self, t_s: float, v_est_world_mps: np.ndarray, v_true_world_mps: np.ndarray, z_est_m: float,
               z_true_m: float, contact_est: dict[str, bool], foot_force_true_N: dict[str, float]) -> None:
        self._t.append(float(t_s))
        self._v_err.append(np.asarray(v_est_world_mps, dtype=float) - np.asarray(v_true_world_mps, dtype=float))
        self._z_err.append(float(z_est_m) - float(z_true_m))
        self._contact_est.append([bool(contact_est[s]) for s in SIDES])
        self._contact_true.append([foot_force_true_N[s] > self.contact_threshold_N for s in SIDES])

    def velocity_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """(t_s (n,), estimated minus true pelvis velocity (n, 3) m/s, world axes) of the samples so far."""
        return np.asarray(self._t), np.asarray(self._v_err).reshape(-1, 3)

    def metrics(self, settle_s: float) -> dict[str, float | None]:
        """The ESTIMATION_METRIC_NAMES over the samples at t >= settle_s (None where undefined)."""
        out: dict[str, float | None] = {name: None for name in ESTIMATION_METRIC_NAMES}
        t = np.asarray(self._t)
        keep = t >= settle_s
        if not keep.any():
            return out
        v_err = np.asarray(self._v_err)[keep]
        out["est_vel_rms_mps"] = float(np.sqrt(np.mean(np.sum(v_err ** 2, axis=1))))
        out["est_height_err_m"] = float(np.sqrt(np.mean(np.asarray(self._z_err)[keep] ** 2)))
        true_c, est_c = np.asarray(self._contact_true)[keep], np.asarray(self._contact_est)[keep]
        out["contact_mismatch"] = float(np.mean(true_c != est_c))
        missed = 0
        for rising, name in ((True, "touchdown_delay_s"), (False, "liftoff_delay_s")):
            delays: list[float] = []
            for i in range(len(SIDES)):
                d, m = event_delays_s(t[keep], true_c[:, i], est_c[:, i], rising, self.event_window_s)
                delays += d
                missed += m
            out[name] = float(np.mean(delays)) if delays else None
        out["contact_events_missed"] = float(missed)
        return out
