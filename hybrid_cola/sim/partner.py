"""The simulated human partner: a wrench applied at the partner's end of the carried object.

Following the COLA release (docs/method.md, the partner), the partner is three independent controllers
running at the physics rate:

- height: PD on the end height towards a rate-limited target, plus gravity feed-forward for the
  share of the object's weight the partner supports, |F_z| <= 300 N;
- horizontal velocity: PID on the velocity error of the partner end (world frame), integral term
  clamped per axis, output norm clamped to 100 N;
- yaw: PD on the object's yaw towards a target integrated from the reference yaw rate, |tau| <= 10 N m.

Sign convention: every force and torque returned here is applied BY the partner ON the object, at
the partner's end of the object, expressed in the world frame (z up). A positive `force_world_N[2]`
lifts the object; a positive `yaw_torque_Nm` turns it counter-clockwise seen from above.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from hybrid_cola.mathutil import clamp, yaw_rotation_2d  # noqa: F401  (yaw_rotation_2d: part of this module's API)
from hybrid_cola.types import GRAVITY_MPS2, PartnerReference
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive


def wrap_angle_rad(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return float((angle_rad + np.pi) % (2.0 * np.pi) - np.pi)


@dataclass(frozen=True)
class PartnerGains:
    """Partner controller gains and limits (defaults: COLA release, docs/method.md).

    The integral state is kept as a force: `vel_integral_max_N` clamps ki * integral(error) per axis.
    """

    height_kp_Npm: float = 800.0
    height_kd_Nspm: float = 35.0
    height_force_max_N: float = 300.0
    height_target_rate_max_mps: float = 0.2
    vel_kp_Nspm: float = 30.0
    vel_ki_Npm: float = 60.0
    vel_kd_Ns2pm: float = 0.1
    vel_force_max_N: float = 100.0
    vel_integral_max_N: float = 15.0
    yaw_kp_Nmprad: float = 40.0
    yaw_kd_Nmsprad: float = 4.0
    yaw_torque_max_Nm: float = 10.0

    _GAIN_FIELDS = (
        "height_kp_Npm", "height_kd_Nspm", "vel_kp_Nspm", "vel_ki_Npm", "vel_kd_Ns2pm",
        "yaw_kp_Nmprad", "yaw_kd_Nmsprad",
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not np.isfinite(value):
                raise ValueError(f"PartnerGains.{f.name} must be finite, got {value}")
            if f.name in self._GAIN_FIELDS:
                if value < 0.0:
                    raise ValueError(f"PartnerGains.{f.name} must be >= 0, got {value}")
            elif value <= 0.0:
                raise ValueError(f"PartnerGains.{f.name} must be > 0, got {value}")

    def scaled(self, factor: float) -> PartnerGains:
        """Copy with every P/I/D gain multiplied by `factor` (episode randomisation, x0.8-1.2).

        The clamps and the height-target rate limit are limits of the partner, not gains: unchanged.
        """
        if not is_finite_positive(factor):
            raise ValueError(f"gain scale factor must be finite and > 0, got {factor}")
        return dataclasses.replace(self, **{name: getattr(self, name) * factor for name in self._GAIN_FIELDS})


@dataclass(frozen=True)
class PartnerState:
    """Measured state of the partner's end of the object.

    pos_end_world_m: (3,) partner end position, world frame (m).
    vel_end_world_mps: (3,) partner end linear velocity, world frame (m/s).
    yaw_object_rad: object yaw about world z (rad).
    yaw_rate_object_radps: object yaw rate about world z (rad/s).
    ground_height_m: terrain height below the partner end (m); the controlled end height is
        pos_end_world_m[2] - ground_height_m (0 on flat ground).
    """

    pos_end_world_m: np.ndarray
    vel_end_world_mps: np.ndarray
    yaw_object_rad: float
    yaw_rate_object_radps: float
    ground_height_m: float = 0.0

    def __post_init__(self) -> None:
        # scalar checks: this runs at the physics rate, where numpy's per-call overhead dominates
        for name in ("pos_end_world_m", "vel_end_world_mps"):
            value = getattr(self, name)
            if type(value) is not np.ndarray or value.dtype != np.float64:
                value = np.asarray(value, dtype=float)
                object.__setattr__(self, name, value)
            if value.shape != (3,) or not all(map(math.isfinite, value.tolist())):
                raise ValueError(f"PartnerState.{name} must be a finite (3,) array, got {value!r}")
        for name in ("yaw_object_rad", "yaw_rate_object_radps", "ground_height_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"PartnerState.{name} must be finite, got {getattr(self, name)}")

    @property
    def end_height_m(self) -> float:
        """Partner end height above the ground below it (m)."""
        return float(self.pos_end_world_m[2] - self.ground_height_m)


@dataclass(frozen=True)
class PartnerWrench:
    """Wrench applied BY the partner ON the object at the partner end, world frame.

    force_world_N: (3,) force (N); yaw_torque_Nm: torque about world z (N m).
    """

    force_world_N: np.ndarray
    yaw_torque_Nm: float

    @property
    def force_xy_world_N(self) -> np.ndarray:
        """(2,) horizontal part of the force (N), the quantity the 'partner force' metric averages."""
        return self.force_world_N[:2].copy()


class PartnerController:
    """Height PD + horizontal velocity PID + yaw PD partner (see module docstring).

    Args:
        gains: controller gains and limits.
        dt_s: control period (s): the physics step (200 Hz; 400 Hz in the COLA release).
        supported_mass_kg: mass whose weight the partner carries (gravity feed-forward, kg),
            typically the partner's share of the object mass.

    Internal state (cleared by `reset`, initialised from the measured state on the first step):
    the rate-limited height target, the yaw target, the velocity integral and the previous error.
    """

    def __init__(self, gains: PartnerGains, dt_s: float, supported_mass_kg: float) -> None:
        if not is_finite_positive(dt_s):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
        if not is_finite_nonnegative(supported_mass_kg):
            raise ValueError(f"supported_mass_kg must be finite and >= 0, got {supported_mass_kg}")
        self.gains = gains
        self.dt_s = float(dt_s)
        self.supported_mass_kg = float(supported_mass_kg)
        self.reset()

    def reset(self) -> None:
        """Forget all internal state (start of an episode)."""
        self._height_target_m: float | None = None
        self._yaw_target_rad: float | None = None
        self._vel_integral_N = (0.0, 0.0)  # (x, y) N
        self._vel_err_prev_mps: tuple[float, float] | None = None

    @property
    def height_target_m(self) -> float | None:
        """Current rate-limited end-height target (m); None before the first step."""
        return self._height_target_m

    @property
    def yaw_target_rad(self) -> float | None:
        """Current yaw target (rad, wrapped to [-pi, pi)); None before the first step."""
        return self._yaw_target_rad

    def step(self, ref: PartnerReference, state: PartnerState) -> PartnerWrench:
        """Advance the controller by one period and return the wrench on the object."""
        force_z_N = self._height_force_N(ref.end_height_m, state)
        force_x_N, force_y_N = self._horizontal_force_N(ref.vel_xy_object_mps, state)
        torque_Nm = self._yaw_torque_Nm(ref.yaw_rate_radps, state)
        return PartnerWrench(np.array([force_x_N, force_y_N, force_z_N]), torque_Nm)

    def _height_force_N(self, end_height_ref_m: float, state: PartnerState) -> float:
        g = self.gains
        height_m = state.end_height_m
        previous_m = height_m if self._height_target_m is None else self._height_target_m
        max_step_m = g.height_target_rate_max_mps * self.dt_s
        target_m = previous_m + clamp(end_height_ref_m - previous_m, -max_step_m, max_step_m)
        target_rate_mps = (target_m - previous_m) / self.dt_s
        self._height_target_m = target_m
        force_N = (g.height_kp_Npm * (target_m - height_m)
                   + g.height_kd_Nspm * (target_rate_mps - state.vel_end_world_mps[2])
                   + self.supported_mass_kg * GRAVITY_MPS2)
        return clamp(force_N, -g.height_force_max_N, g.height_force_max_N)

    def _horizontal_force_N(self, vel_xy_object_mps: np.ndarray, state: PartnerState) -> tuple[float, float]:
        # scalar arithmetic: this runs at the physics rate and numpy's overhead on 2-vectors dominates it
        g, dt = self.gains, self.dt_s
        c, s = math.cos(state.yaw_object_rad), math.sin(state.yaw_object_rad)
        vx, vy = (float(v) for v in vel_xy_object_mps[:2])
        vex, vey = state.vel_end_world_mps[:2].tolist()
        ex = c * vx - s * vy - vex
        ey = s * vx + c * vy - vey
        lim = g.vel_integral_max_N
        ix = clamp(self._vel_integral_N[0] + g.vel_ki_Npm * ex * dt, -lim, lim)
        iy = clamp(self._vel_integral_N[1] + g.vel_ki_Npm * ey * dt, -lim, lim)
        self._vel_integral_N = (ix, iy)
        if self._vel_err_prev_mps is None:
            rx = ry = 0.0
        else:
            rx = (ex - self._vel_err_prev_mps[0]) / dt
            ry = (ey - self._vel_err_prev_mps[1]) / dt
        self._vel_err_prev_mps = (ex, ey)
        fx = g.vel_kp_Nspm * ex + ix + g.vel_kd_Ns2pm * rx
        fy = g.vel_kp_Nspm * ey + iy + g.vel_kd_Ns2pm * ry
        norm = math.hypot(fx, fy)
        if norm > g.vel_force_max_N:
            fx, fy = fx * g.vel_force_max_N / norm, fy * g.vel_force_max_N / norm
        return fx, fy

    def _yaw_torque_Nm(self, yaw_rate_ref_radps: float, state: PartnerState) -> float:
        g = self.gains
        previous_rad = state.yaw_object_rad if self._yaw_target_rad is None else self._yaw_target_rad
        self._yaw_target_rad = wrap_angle_rad(previous_rad + yaw_rate_ref_radps * self.dt_s)
        err_rad = wrap_angle_rad(self._yaw_target_rad - state.yaw_object_rad)
        torque_Nm = g.yaw_kp_Nmprad * err_rad + g.yaw_kd_Nmsprad * (yaw_rate_ref_radps - state.yaw_rate_object_radps)
        return clamp(torque_Nm, -g.yaw_torque_max_Nm, g.yaw_torque_max_Nm)
