"""The expert's hand assist: a joint-target correction with which the hands push the object along
the partner's force, so that the robot takes a share of the horizontal effort.

The partner (a velocity PID on its end of the object) pulls with F (N, world, horizontal). The
hands push the object with `fraction` x F between them (half each): the joint torque of a force f
that a hand applies to the object is tau = J^T f, J (3, 29) the hand point's translational Jacobian
with respect to the joint velocities. Only the arm joints carry it (the legs and the waist stay the
WBC's). The residual channel adds tau = K dq after the QP (`controllers.wbc`, K the residual
stiffness), so the correction is dq = tau / K.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hand_assist_torque_Nm", "hand_assist_joint_correction_rad"]


def hand_assist_torque_Nm(hand_jacobians_world: np.ndarray, force_partner_world_N: np.ndarray, fraction: float,
                          joint_mask: np.ndarray) -> np.ndarray:
    """Joint torques (29,) (N m) with which the hands push the object with fraction x F (half each).

    hand_jacobians_world: (n_hands, 3, 29) translational Jacobians, world frame (m/rad);
    force_partner_world_N: the partner's force on the object, (2,) horizontal or (3,) (its z is
    dropped); joint_mask: (29,) bool, the joints that carry the torque (others 0).
    """
    jac = np.asarray(hand_jacobians_world, dtype=float)
    force = np.zeros(3)
    force[:2] = np.asarray(force_partner_world_N, dtype=float)[:2]
    if not np.isfinite(force).all():
        force[:] = 0.0
    per_hand_N = fraction * force / jac.shape[0]
    tau = np.einsum("hij,i->j", jac, per_hand_N)
    return np.where(np.asarray(joint_mask, dtype=bool), tau, 0.0)


def hand_assist_joint_correction_rad(hand_jacobians_world: np.ndarray, force_partner_world_N: np.ndarray,
                                     fraction: float, joint_mask: np.ndarray,
                                     stiffness_Nm_per_rad: np.ndarray) -> np.ndarray:
    """The joint-target correction dq (29,) (rad) whose residual torque K dq is `hand_assist_torque_Nm`."""
    tau = hand_assist_torque_Nm(hand_jacobians_world, force_partner_world_N, fraction, joint_mask)
    stiffness = np.asarray(stiffness_Nm_per_rad, dtype=float)
    return np.divide(tau, stiffness, out=np.zeros_like(tau), where=stiffness > 0)
