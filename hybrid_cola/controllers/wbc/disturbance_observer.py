"""Unknown external force on the robot, from the CoM acceleration the QP did not predict.

The torque QP predicts the CoM acceleration its torques produce, knowing the hand loads. A
force it does not know (a push on the torso, a partner force the hand estimate misses) shows as
the difference between the measured and the predicted CoM acceleration. The observer integrates
that difference, so its estimate converges to the steady part of the unknown force:

    F_hat <- F_hat + (dt / time_constant_s) * (m (a_meas - a_pred) - (F_hat - F_hat_used)),

where a_pred is the acceleration the QP predicted WITH F_hat_used, the estimate it was given,
so m (a_meas - a_pred) ~ F_true - F_hat_used. The QP applies the estimate at one frame of the
robot (`DisturbanceObserverConfig.frame`, the torso: where a push acts): its generalised force is
J_frame^T F_hat.
"""

from __future__ import annotations

import math

import numpy as np

from hybrid_cola.controllers.wbc.config import DisturbanceObserverConfig


class DisturbanceObserver:
    """Unknown external force estimate F_hat (3,) N, world frame, updated once per control tick."""

    def __init__(self, cfg: DisturbanceObserverConfig, mass_kg: float, dt_s: float):
        if not (math.isfinite(mass_kg) and mass_kg > 0.0 and math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"DisturbanceObserver: mass_kg and dt_s must be > 0, got {mass_kg}, {dt_s}")
        self.cfg, self.mass_kg, self.dt_s = cfg, float(mass_kg), float(dt_s)
        self.force_N = np.zeros(3)
        self._com_vel_prev_mps: tuple[float, float, float] | None = None
        self._com_acc_pred_mps2: np.ndarray | None = None

    def update(self, com_vel_mps: np.ndarray) -> np.ndarray:
        """Update from the measured CoM velocity (3,) m/s of this tick; returns F_hat (3,) N.

        Needs the prediction of the previous tick (`set_prediction`); before one, F_hat stays.
        """
        # scalar arithmetic on the 3-vectors (the same IEEE operations as numpy's, without its per-call cost)
        vx, vy, vz = (float(c) for c in com_vel_mps)
        cfg = self.cfg
        if cfg.enabled and self._com_vel_prev_mps is not None and self._com_acc_pred_mps2 is not None:
            (px, py, pz), (ax, ay, az) = self._com_vel_prev_mps, self._com_acc_pred_mps2.tolist()
            m, dt = self.mass_kg, self.dt_s
            innovation_N = [m * ((vx - px) / dt - ax), m * ((vy - py) / dt - ay), m * ((vz - pz) / dt - az)]
            if cfg.horizontal_only:
                innovation_N[2] = 0.0
            gain = dt / cfg.time_constant_s
            fx, fy, fz = (f + gain * i for f, i in zip(self.force_N.tolist(), innovation_N))
            norm = math.sqrt(fx * fx + fy * fy + fz * fz)
            if norm > cfg.max_force_N:
                scale = cfg.max_force_N / norm
                fx, fy, fz = fx * scale, fy * scale, fz * scale
            self.force_N = np.array([fx, fy, fz])
        self._com_vel_prev_mps = (vx, vy, vz)
        return self.force_N

    def set_prediction(self, com_acc_pred_mps2: np.ndarray | None) -> None:
        """The CoM acceleration (3,) m/s^2 the QP predicted for this tick, with `force_N` known
        to it; None when the tick had no QP prediction (its fallback was the joint PD)."""
        self._com_acc_pred_mps2 = None if com_acc_pred_mps2 is None else np.asarray(com_acc_pred_mps2, dtype=float).copy()
