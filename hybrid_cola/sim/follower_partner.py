"""A partner that follows: a compliant human model that goes where the object pulls it (the `lead` suite).

The human is an admittance per axis (world frame), driven by the wrench the object exerts on the
human's hands, which is minus the wrench the partner applies on the object:

    M dv/dt + D v = F_received,xy                         (horizontal, v: hand velocity, m/s)
    M dvz/dt + D vz = F_received,z + m_share g             (vertical: the weight share is carried)
    J dw/dt + D_yaw w = tau_received,z                     (yaw, w: yaw rate, rad/s)

and the velocities it settles on are the reference that the partner's controller
(`sim.partner.PartnerController`) tracks: its velocity PID keeps the object end at v, its height PD at
the end height h, its yaw PD at the yaw integrated from w. A steady pull F moves the human at F / D; a
pull that starts from rest accelerates it at F / M. The end height follows the vertical admittance
(the partner's end goes down or up when the robot presses or lifts it beyond the partner's weight
share) and keeps the object level: a person holding the other end lowers it when the robot's end
goes down,

    dh/dt = vz + (h_level - h) / tau_level,    h in `end_height_range_m` (what a person's arms reach),

with h_level the height above the partner's ground at which the two ends are level.

Per-episode parameters are drawn from `FollowerParams`' ranges with the episode's generator
(`FollowerParams.sampled`), so that every seed meets a different person.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hybrid_cola.mathutil import clamp
from hybrid_cola.types import GRAVITY_MPS2, PartnerReference
from hybrid_cola.validation import is_finite_positive

__all__ = ["FollowerParams", "FollowerPartner"]


@dataclass(frozen=True)
class FollowerParams:
    """The follower's admittance: nominal values and the per-episode sampling ranges.

    mass_kg, damping_Nspm: M and D of each translational axis (steady speed F / D).
    yaw_inertia_kgm2, yaw_damping_Nmsprad: J and D_yaw of the yaw axis.
    end_height_range_m: the partner end's height above the ground below it stays in this range.
    level_time_constant_s: tau_level, how fast the partner brings its end level with the robot's.
    mass_range_kg, damping_range_Nspm: `sampled` draws M and D uniformly from these; J and D_yaw
        scale with M / mass_kg and D / damping_Nspm.
    """

    mass_kg: float = 15.0
    damping_Nspm: float = 60.0
    yaw_inertia_kgm2: float = 2.0
    yaw_damping_Nmsprad: float = 10.0
    end_height_range_m: tuple[float, float] = (0.35, 1.0)
    level_time_constant_s: float = 0.5
    mass_range_kg: tuple[float, float] = (12.0, 18.0)
    damping_range_Nspm: tuple[float, float] = (50.0, 70.0)

    def __post_init__(self) -> None:
        for name in ("mass_kg", "damping_Nspm", "yaw_inertia_kgm2", "yaw_damping_Nmsprad", "level_time_constant_s"):
            if not is_finite_positive(getattr(self, name)):
                raise ValueError(f"FollowerParams.{name} must be finite and > 0, got {getattr(self, name)}")
        for name in ("end_height_range_m", "mass_range_kg", "damping_range_Nspm"):
            low, high = getattr(self, name)
            if not (is_finite_positive(low) and is_finite_positive(high) and low <= high):
                raise ValueError(f"FollowerParams.{name} must be (low, high) with 0 < low <= high, got {(low, high)}")

    def sampled(self, rng: np.random.Generator) -> FollowerParams:
        """A copy with M and D drawn from their ranges (two draws of `rng`, M first)."""
        mass = float(rng.uniform(*self.mass_range_kg))
        damping = float(rng.uniform(*self.damping_range_Nspm))
        return FollowerParams(
            mass_kg=mass, damping_Nspm=damping,
            yaw_inertia_kgm2=self.yaw_inertia_kgm2 * mass / self.mass_kg,
            yaw_damping_Nmsprad=self.yaw_damping_Nmsprad * damping / self.damping_Nspm,
            end_height_range_m=self.end_height_range_m, level_time_constant_s=self.level_time_constant_s,
            mass_range_kg=self.mass_range_kg,
            damping_range_Nspm=self.damping_range_Nspm)


class FollowerPartner:
    """The follower's admittance state; `reference` advances it one period and gives the partner's reference.

    Args:
        params: the admittance (already sampled for the episode).
        dt_s: the period (s) at which `reference` is called (the physics step).
        supported_mass_kg: the object mass whose weight the partner carries (kg).
        end_height_m: the partner end's initial height above the ground (m).

    State: vel_world_mps (3,) the human's hand velocity (world frame, m/s), yaw_rate_radps, and
    end_height_m, the height the partner's end is held at (m above the ground below it).
    """

    def __init__(self, params: FollowerParams, dt_s: float, supported_mass_kg: float, end_height_m: float) -> None:
        if not is_finite_positive(dt_s):
            raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
        if not (math.isfinite(supported_mass_kg) and supported_mass_kg >= 0.0):
            raise ValueError(f"supported_mass_kg must be finite and >= 0, got {supported_mass_kg}")
        if not math.isfinite(end_height_m):
            raise ValueError(f"end_height_m must be finite, got {end_height_m}")
        self.params = params
        self.dt_s = float(dt_s)
        self.weight_N = float(supported_mass_kg) * GRAVITY_MPS2
        self.vel_world_mps = np.zeros(3)
        self.yaw_rate_radps = 0.0
        self.end_height_m = clamp(float(end_height_m), *params.end_height_range_m)

    def reference(self, applied_force_world_N: np.ndarray, applied_yaw_torque_Nm: float,
                  object_yaw_rad: float, level_height_m: float) -> PartnerReference:
        """Advance the admittance by one period under the wrench the partner last applied on the
        object (force (3,) N world frame, yaw torque N m) and return the reference for the partner's
        controller (velocity in the object's heading frame at `object_yaw_rad`). level_height_m:
        h_level, the partner end's height above its ground that would put it level with the robot's end."""
        p, dt = self.params, self.dt_s
        received = -np.asarray(applied_force_world_N, dtype=float)
        received[2] += self.weight_N
        self.vel_world_mps = self.vel_world_mps + dt / p.mass_kg * (received - p.damping_Nspm * self.vel_world_mps)
        self.yaw_rate_radps += dt / p.yaw_inertia_kgm2 * (-float(applied_yaw_torque_Nm) - p.yaw_damping_Nmsprad * self.yaw_rate_radps)
        low, high = p.end_height_range_m
        rate_mps = float(self.vel_world_mps[2]) + (float(level_height_m) - self.end_height_m) / p.level_time_constant_s
        self.end_height_m = clamp(self.end_height_m + dt * rate_mps, low, high)
        if self.end_height_m in (low, high):
            self.vel_world_mps[2] = 0.0
        c, s = math.cos(object_yaw_rad), math.sin(object_yaw_rad)
        vx, vy = float(self.vel_world_mps[0]), float(self.vel_world_mps[1])
        return PartnerReference(vel_xy_object_mps=np.array([c * vx + s * vy, -s * vx + c * vy]),
                                yaw_rate_radps=self.yaw_rate_radps, end_height_m=self.end_height_m)
