"""Rewards of the residual teacher (paper Table I + the usual regularisers), as small pure functions.

Each term maps one policy step's quantities to a float; `total_reward` weighs them with a typed
`RewardWeights` and returns the weighted terms too (for logging). Signs: tracking terms are
positive (exp kernels in [0, 1]), penalties are returned as positive magnitudes and subtracted by
their weights.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class RewardWeights:
    """Weights (paper Table I; release values where the paper is silent) and kernel widths."""

    lin_vel_tracking: float = 1.0
    yaw_rate_tracking: float = 1.0
    object_vertical_velocity: float = 0.05
    end_height_difference: float = 10.0
    partner_force: float = 0.002
    action_rate: float = 0.01
    joint_limits: float = 1.0
    torques: float = 1e-5
    termination: float = 10.0
    lin_vel_sigma_mps: float = 0.25  # exp(-|dv|^2 / sigma^2)
    yaw_rate_sigma_radps: float = 0.25
    joint_limit_margin: float = 0.9  # soft limits: this fraction of the URDF range

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"RewardWeights.{name} must be finite and >= 0, got {value}")
        if self.lin_vel_sigma_mps == 0 or self.yaw_rate_sigma_radps == 0:
            raise ValueError("RewardWeights: kernel widths must be > 0")
        if not 0 < self.joint_limit_margin <= 1:
            raise ValueError(f"RewardWeights.joint_limit_margin must be in (0, 1], got {self.joint_limit_margin}")


def lin_vel_tracking(vel_robot_xy_mps: np.ndarray, vel_ref_xy_mps: np.ndarray, sigma_mps: float) -> float:
    """exp(-||v_robot - v_ref||^2 / sigma^2), in [0, 1]; both (2,) in the same frame."""
    err = np.asarray(vel_robot_xy_mps, float) - np.asarray(vel_ref_xy_mps, float)
    return float(np.exp(-float(err @ err) / sigma_mps**2))


def yaw_rate_tracking(yaw_rate_robot_radps: float, yaw_rate_ref_radps: float, sigma_radps: float) -> float:
    """exp(-(w_robot - w_ref)^2 / sigma^2), in [0, 1]."""
    return float(np.exp(-((yaw_rate_robot_radps - yaw_rate_ref_radps) ** 2) / sigma_radps**2))


def object_vertical_velocity(vel_object_z_mps: float) -> float:
    """|v_z| of the object (m/s): a penalty magnitude."""
    return abs(float(vel_object_z_mps))


def end_height_difference(height_partner_end_m: float, height_robot_end_m: float) -> float:
    """|h_partner_end - h_robot_end| (m): a penalty magnitude."""
    return abs(float(height_partner_end_m) - float(height_robot_end_m))


def partner_force(force_partner_xy_N: np.ndarray) -> float:
    """||F_partner,xy|| (N): a penalty magnitude (the human effort)."""
    return float(np.linalg.norm(np.asarray(force_partner_xy_N, float)))


def action_rate(action: np.ndarray, previous_action: np.ndarray) -> float:
    """||a_t - a_{t-1}||^2 of the (scaled) policy actions."""
    d = np.asarray(action, float) - np.asarray(previous_action, float)
    return float(d @ d)


def joint_limits(joint_pos_rad: np.ndarray, lower_rad: np.ndarray, upper_rad: np.ndarray, margin: float) -> float:
    """Sum of how far (rad) joints are outside the soft limits (the central `margin` of the range)."""
    q = np.asarray(joint_pos_rad, float)
    mid, half = 0.5 * (upper_rad + lower_rad), 0.5 * (upper_rad - lower_rad) * margin
    return float(np.sum(np.maximum(mid - half - q, 0.0) + np.maximum(q - (mid + half), 0.0)))


def torques(joint_torque_Nm: np.ndarray) -> float:
    """sum(tau^2) (N^2 m^2)."""
    tau = np.asarray(joint_torque_Nm, float)
    return float(tau @ tau)


@dataclass(frozen=True)
class RewardInputs:
    """Everything the reward reads at one policy step (heading frame for velocities)."""

    vel_robot_xy_mps: np.ndarray
    vel_ref_xy_mps: np.ndarray
    yaw_rate_robot_radps: float
    yaw_rate_ref_radps: float
    vel_object_z_mps: float
    height_partner_end_m: float
    height_robot_end_m: float
    force_partner_xy_N: np.ndarray
    action: np.ndarray
    previous_action: np.ndarray
    joint_pos_rad: np.ndarray
    joint_lower_rad: np.ndarray
    joint_upper_rad: np.ndarray
    joint_torque_Nm: np.ndarray
    terminated: bool


def total_reward(x: RewardInputs, w: RewardWeights) -> tuple[float, dict[str, float]]:
    """Weighted sum of the terms and the weighted terms themselves (positive = rewarded)."""
    terms = {
        "lin_vel_tracking": w.lin_vel_tracking * lin_vel_tracking(x.vel_robot_xy_mps, x.vel_ref_xy_mps, w.lin_vel_sigma_mps),
        "yaw_rate_tracking": w.yaw_rate_tracking * yaw_rate_tracking(x.yaw_rate_robot_radps, x.yaw_rate_ref_radps,
                                                                     w.yaw_rate_sigma_radps),
        "object_vertical_velocity": -w.object_vertical_velocity * object_vertical_velocity(x.vel_object_z_mps),
        "end_height_difference": -w.end_height_difference * end_height_difference(x.height_partner_end_m,
                                                                                   x.height_robot_end_m),
        "partner_force": -w.partner_force * partner_force(x.force_partner_xy_N),
        "action_rate": -w.action_rate * action_rate(x.action, x.previous_action),
        "joint_limits": -w.joint_limits * joint_limits(x.joint_pos_rad, x.joint_lower_rad, x.joint_upper_rad,
                                                       w.joint_limit_margin),
        "torques": -w.torques * torques(x.joint_torque_Nm),
        "termination": -w.termination * float(x.terminated),
    }
    return float(sum(terms.values())), terms
