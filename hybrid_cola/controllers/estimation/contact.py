"""Foot contact from the gait schedule and the foot forces the joint torques imply.

Each foot's normal force is read from the momentum observer's leg rows (`foot_forces_from_leg_residual`):
a leg is a chain that ends at its foot, so its six joints' external torques are J_leg^T w_foot, with
w_foot the ground's wrench on the foot. The schedule is a prior on the threshold: a foot the plan
puts in support is in contact above `force_on_support_N`, a foot the plan swings only above
`force_on_swing_N` (an early touchdown, or a plan that is late); a foot in contact stays so until
its force falls below `force_off_N` (hysteresis against the observer's noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.robots.g1 import SIDES


@dataclass(frozen=True)
class ContactDetectorConfig:
    """Normal-force thresholds (N) of `ContactDetector` (the G1 weighs ~340 N)."""

    force_on_support_N: float = 40.0
    force_on_swing_N: float = 120.0
    force_off_N: float = 25.0

    def __post_init__(self) -> None:
        for name in ("force_on_support_N", "force_on_swing_N", "force_off_N"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"ContactDetectorConfig.{name} must be finite and >= 0, got {value!r}")
        if not self.force_off_N <= min(self.force_on_support_N, self.force_on_swing_N):
            raise ValueError("ContactDetectorConfig.force_off_N must not exceed the on thresholds")


class ContactDetector:
    """`update(force_N, planned_support)` -> side -> in contact (see the module docstring)."""

    def __init__(self, cfg: ContactDetectorConfig = ContactDetectorConfig()):
        self.cfg = cfg
        self.reset()

    def reset(self, contact: dict[str, bool] | None = None) -> None:
        """Set the contact state; None: both feet down (an episode starts standing)."""
        self.contact = {s: True for s in SIDES} if contact is None else dict(contact)

    def update(self, force_N: dict[str, float], planned_support: dict[str, bool] | None) -> dict[str, bool]:
        """force_N: side -> estimated normal force (N, + pushes the foot up); planned_support:
        side -> the gait schedule's support flag, None when there is no plan (all treated as support)."""
        c = self.cfg
        for side in SIDES:
            planned = True if planned_support is None else bool(planned_support[side])
            on_N = c.force_on_support_N if planned else c.force_on_swing_N
            f = float(force_N[side])
            self.contact[side] = f > on_N or (self.contact[side] and f > c.force_off_N)
        return dict(self.contact)


_DIAG6 = np.arange(6)  # the diagonal of a (6, 6) block
LEG_DAMPING = 1e-5  # (m^2): the damped solve's weight: 0.1 % off a standing leg (smallest singular value ~0.1 m), at most 1 / (2 sqrt(1e-5)) = 158 N per N m of noise near a straight knee


def foot_forces_from_leg_residual(J_leg: dict[str, np.ndarray], tau_ext_leg_Nm: dict[str, np.ndarray],
                                  damping: float = LEG_DAMPING) -> dict[str, np.ndarray]:
    """Each foot's wrench (6,) [force N, torque N m], world axes, from its leg's external joint torques.

    J_leg: side -> (6, 6) the foot frame's Jacobian (rows: linear, angular, world axes) restricted
    to the leg's six joints; tau_ext_leg_Nm: side -> (6,) those joints' external torques (the
    momentum observer's residual). Solves J_leg^T w = tau_ext by damped least squares,
    w = (J J^T + damping I)^-1 J tau: a straight knee makes J_leg singular, and the plain solve
    then reads the residual's noise as kilonewtons.
    """
    J = np.stack([J_leg[s] for s in SIDES])  # (sides, 6, 6): one batched solve for both feet
    A = J @ J.transpose(0, 2, 1)
    A[:, _DIAG6, _DIAG6] += damping
    b = np.einsum("sij,sj->si", J, np.stack([tau_ext_leg_Nm[s] for s in SIDES]))
    w = np.linalg.solve(A, b[..., None])[..., 0]
    return {s: w[i] for i, s in enumerate(SIDES)}
