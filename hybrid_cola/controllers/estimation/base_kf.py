"""Linear Kalman filter of the pelvis position and velocity from the IMU and the stance feet.

The filter of legged robots' state estimation (Bloesch et al., RSS 2012; the linear form of MIT
Cheetah 3 and legged_control): with the orientation R_world_base given (the IMU's), the state

    x = [p_world_base (3), v_world_base (3), p_world_foot_left (3), p_world_foot_right (3)
         (, b_world_accel (3))]  (12,) or, with the bias state, (15,)

evolves linearly under the measured acceleration a = R f_imu + g_world less its bias b:

    p += v dt + (a - b) dt^2 / 2,    v += (a - b) dt,    feet and b constant (random walks).

and each foot's kinematics give two linear measurements, in the world axes:

    p_foot - p = R r_base_foot              (the foot's position relative to the pelvis),
    0 = v + R v_base_foot  (in stance)      (a planted foot does not move).

r_base_foot and v_base_foot (the foot's velocity relative to the pelvis, `omega x r + J qd`) come
from the joint encoders and the gyro. A foot's trust (its contact probability, 0..1) scales its
noises: a swinging foot (trust 0) has its process and measurement noises raised by
`1 + swing_noise_factor`, so it follows the kinematics and leaves the pelvis estimate alone.

b is what the accelerometer's reading is off by in the world axes: its own bias, and gravity leaking
through the IMU's roll and pitch error (g x 5 mrad = 0.05 m/s^2), which a filter without it turns
into a steady velocity error (~0.02 m/s). The stance feet's zero-velocity measurements make it
observable. Off by default (`BaseKFConfig.accel_bias_walk_mps2` = `accel_bias_init_mps2` = 0: the
12-state filter, b = 0); docs/state-estimation.md has the measurements.

The absolute position is not observable (no map, no ground truth): it is odometry, and the filter's
world frame is the one it was reset in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.robots.g1 import SIDES
from hybrid_cola.types import GRAVITY_MPS2

STATE_DIM = 12  # without the bias state
P_SLICE, V_SLICE = slice(0, 3), slice(3, 6)
FOOT_SLICES = {side: slice(6 + 3 * i, 9 + 3 * i) for i, side in enumerate(SIDES)}
B_SLICE = slice(12, 15)  # the bias state, when there is one
GRAVITY_WORLD_MPS2 = np.array([0.0, 0.0, -GRAVITY_MPS2])


@dataclass(frozen=True)
class BaseKFConfig:
    """Noise densities of `BaseStateKF` (standard deviations; per sample where said).

    accel_noise_mps2: acceleration noise driving v (per step; IMU noise plus model error).
    base_pos_noise_m: random walk of p per step beyond v dt (model error).
    foot_noise_m: random walk of a stance foot per step (slip, sole roll). Small: the feet's
        positions are what pins the odometry's world frame to the ground; with 1e-4 m the feet
        followed the pelvis, and the frame drifted ~0.6 mm/s with the accelerometer's bias.
    kin_pos_noise_m: the kinematic foot position (encoder noise, link flexibility).
    kin_vel_noise_mps: the stance foot's zero-velocity measurement (foot roll, impacts).
    swing_noise_factor: a swinging foot's noises are multiplied by 1 + this (1e8 with foot_noise_m
        1e-6: a swinging foot's random walk is 1 cm per step, it follows its kinematics).
    accel_bias_walk_mps2: random walk of the acceleration bias b per step (0: b stays at 0, the
        filter without it).
    accel_bias_init_mps2: std of b at the reset (0 with a zero walk: no bias state).
    """

    accel_noise_mps2: float = 0.1
    base_pos_noise_m: float = 1e-4
    foot_noise_m: float = 1e-6
    kin_pos_noise_m: float = 0.003
    kin_vel_noise_mps: float = 0.02
    swing_noise_factor: float = 1e8
    accel_bias_walk_mps2: float = 0.0
    accel_bias_init_mps2: float = 0.0

    def __post_init__(self) -> None:
        for name in ("accel_noise_mps2", "base_pos_noise_m", "foot_noise_m", "kin_pos_noise_m",
                     "kin_vel_noise_mps", "swing_noise_factor"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f"BaseKFConfig.{name} must be finite and > 0, got {value!r}")
        for name in ("accel_bias_walk_mps2", "accel_bias_init_mps2"):  # 0: no bias state
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"BaseKFConfig.{name} must be finite and >= 0, got {value!r}")

    @property
    def has_accel_bias(self) -> bool:
        """Whether the filter carries the bias state b (either of its noises > 0)."""
        return self.accel_bias_walk_mps2 > 0.0 or self.accel_bias_init_mps2 > 0.0


class BaseStateKF:
    """The linear KF of the module docstring; `reset` before the first `predict`."""

    def __init__(self, cfg: BaseKFConfig = BaseKFConfig()):
        self.cfg = cfg
        self.has_bias = cfg.has_accel_bias
        n = STATE_DIM + 3 * self.has_bias
        self.x = np.zeros(n)
        self.P = np.eye(n)
        n_meas = 6 * len(SIDES)
        self._I = np.eye(n)
        self._q = np.empty(n)
        self._z = np.empty(n_meas)
        self._r_diag = np.empty(n_meas)
        self._H = np.zeros((n_meas, n))
        for i, side in enumerate(SIDES):
            rows = slice(6 * i, 6 * i + 3)
            self._H[rows, P_SLICE] = -np.eye(3)
            self._H[rows, FOOT_SLICES[side]] = np.eye(3)
            self._H[6 * i + 3:6 * i + 6, V_SLICE] = np.eye(3)

    def reset(self, p_world_base_m: np.ndarray, v_world_base_mps: np.ndarray,
              p_world_foot_m: dict[str, np.ndarray], std_pos_m: float = 1e-3, std_vel_mps: float = 1e-2) -> None:
        """Start at a known state: pelvis position (3,), velocity (3,), each foot's position (3,)."""
        self.x[P_SLICE] = p_world_base_m
        self.x[V_SLICE] = v_world_base_mps
        for side in SIDES:
            self.x[FOOT_SLICES[side]] = p_world_foot_m[side]
        if self.has_bias:
            self.x[B_SLICE] = 0.0
        self.P = np.diag([std_pos_m ** 2] * 3 + [std_vel_mps ** 2] * 3 + [std_pos_m ** 2] * 3 * len(SIDES)
                         + [self.cfg.accel_bias_init_mps2 ** 2] * 3 * self.has_bias)

    @property
    def p_world_base_m(self) -> np.ndarray:
        return self.x[P_SLICE].copy()

    @property
    def v_world_base_mps(self) -> np.ndarray:
        return self.x[V_SLICE].copy()

    def p_world_foot_m(self, side: str) -> np.ndarray:
        return self.x[FOOT_SLICES[side]].copy()

    @property
    def accel_bias_world_mps2(self) -> np.ndarray:
        """b (3,): the estimated error of the world acceleration R f_imu + g (m/s^2); 0 without the
        bias state."""
        return self.x[B_SLICE].copy() if self.has_bias else np.zeros(3)

    def predict(self, accel_world_mps2: np.ndarray, dt_s: float, trust: dict[str, float]) -> None:
        """Propagate by dt_s under the world acceleration (3,) (gravity included: R f_imu + g).

        trust: side -> contact probability 0..1 (scales the feet's random walk).
        """
        c, x, P = self.cfg, self.x, self.P
        a = np.asarray(accel_world_mps2, dtype=float)
        if self.has_bias:
            a = a - x[B_SLICE]
        x[P_SLICE] += x[V_SLICE] * dt_s + 0.5 * dt_s * dt_s * a
        x[V_SLICE] += a * dt_s
        # P <- F P F^T, F = I + dt E_pv (- dt^2 / 2 E_pb - dt E_vb with the bias; E_pv: the p <- v
        # block, ...): rows first (F P, the p rows before the v rows they read), then columns
        if self.has_bias:
            half_dt2 = 0.5 * dt_s * dt_s
            P[P_SLICE, :] += dt_s * P[V_SLICE, :] - half_dt2 * P[B_SLICE, :]
            P[V_SLICE, :] -= dt_s * P[B_SLICE, :]
            P[:, P_SLICE] += dt_s * P[:, V_SLICE] - half_dt2 * P[:, B_SLICE]
            P[:, V_SLICE] -= dt_s * P[:, B_SLICE]
        else:
            P[P_SLICE, :] += dt_s * P[V_SLICE, :]
            P[:, P_SLICE] += dt_s * P[:, V_SLICE]
        q = self._q
        q[P_SLICE] = c.base_pos_noise_m ** 2
        q[V_SLICE] = (c.accel_noise_mps2 * dt_s) ** 2
        for side in SIDES:
            q[FOOT_SLICES[side]] = (1.0 + (1.0 - trust[side]) * c.swing_noise_factor) * c.foot_noise_m ** 2
        if self.has_bias:
            q[B_SLICE] = c.accel_bias_walk_mps2 ** 2
        P.flat[::len(q) + 1] += q  # the diagonal

    def correct(self, R_world_base: np.ndarray, r_base_foot_m: dict[str, np.ndarray],
                v_base_foot_mps: dict[str, np.ndarray], trust: dict[str, float],
                extra_vel_noise_mps: dict[str, float] | None = None) -> None:
        """Fuse both feet's kinematics.

        R_world_base: (3, 3) the pelvis orientation. r_base_foot_m, v_base_foot_mps: side -> (3,)
        the foot's position and velocity relative to the pelvis, pelvis axes. trust: side -> 0..1.
        extra_vel_noise_mps: side -> a further std (m/s) of that foot's zero-velocity measurement,
        added in quadrature (a foot rolling on an edge: `StateEstimator`); None: none.
        """
        c = self.cfg
        z, r_diag = self._z, self._r_diag
        for i, side in enumerate(SIDES):
            scale = 1.0 + (1.0 - trust[side]) * c.swing_noise_factor
            extra = 0.0 if extra_vel_noise_mps is None else extra_vel_noise_mps[side] ** 2
            z[6 * i:6 * i + 3] = R_world_base @ r_base_foot_m[side]
            z[6 * i + 3:6 * i + 6] = -(R_world_base @ v_base_foot_mps[side])
            r_diag[6 * i:6 * i + 3] = c.kin_pos_noise_m ** 2
            r_diag[6 * i + 3:6 * i + 6] = scale * (c.kin_vel_noise_mps ** 2 + extra)
        H, P = self._H, self.P
        innovation = z - H @ self.x
        PHt = P @ H.T
        S = H @ PHt
        S.flat[::S.shape[0] + 1] += r_diag
        K = np.linalg.solve(S, PHt.T).T
        self.x += K @ innovation
        IKH = self._I - K @ H
        self.P = IKH @ P @ IKH.T + (K * r_diag) @ K.T  # Joseph form: stays symmetric positive definite
