"""The privileged expert that initialises the teacher (behaviour cloning before PPO).

PPO on 2 cores from a zero residual is slow to discover that the command channel must walk with
the partner. The expert is a hand-written privileged residual policy that already does: its
command correction brings the WBC command from the policy's goal to

    oracle command (partner's commanded motion, lever arm, end height)
        + force_gain * F_heading + [i_x, i_y, 0, 0],

F_heading: the partner's true horizontal force on the object in the robot's heading frame; i
(m/s) integrates it, di/dt = force_integral_gain * F_heading, clamped to `integral_limit_mps`.
The partner is a velocity PID (docs/method.md, the partner): when the robot starts late or lags, the
PID's integral winds up and keeps pulling until the object has caught up with the partner's
reference *position*; the oracle velocity alone never catches up, the force term does (the robot
walks faster while it is pulled). Measured (box, straight / backward / turn, 0.2-0.4 m/s, 2 seeds,
8 s): partner force 9.95 N for the oracle alone, 5.4 N with force_gain 0.02 (m/s)/N; an integral
gain of 0.02 (m/s)/(N s) made it worse (10.3 N: it fights the partner's own integrator), so the
default is proportional only. While the oracle turns, the force term is bounded to 0.05 m/s per
axis (unbounded, it makes long turns fall: `ExpertConfig`). Its joint correction is the hand
assist (`hand_assist.py`: the hands push the object with hand_assist_fraction x the partner's
force; zero by default). The teacher is first cloned from it (DAgger); PPO may then fine-tune it on the Table I rewards
(`TeacherTrainConfig`: off by default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_cola.learning.hand_assist import hand_assist_joint_correction_rad
from hybrid_cola.learning.residual import ACTION_DIM, ResidualActionConfig
from hybrid_cola.mathutil import clip_array, yaw_rotation_2d
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.types import RobotCommand
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

__all__ = ["ExpertConfig", "PrivilegedExpert", "expert_command_action"]


@dataclass(frozen=True)
class ExpertConfig:
    """force_integral_gain: (m/s) per (N s); integral_limit_mps: |i| bound per axis (m/s);
    force_gain: proportional (m/s) per N on the same force; force_velocity_limit_mps: if set, the
    bound per axis (m/s) of the whole force term (proportional + integral), always.
    turning_force_velocity_limit_mps: if set, the same bound but only while the oracle command
    turns (|wz| > turning_yaw_rate_radps, rad/s). The defaults (bounded at 0.05 m/s in turns
    only) are the shipped recipe. Unbounded (None, None) the term makes the expert fall in long
    turns (3 of 16 20 s `turn` / `squat` episodes, and the policies
    cloned from it fall in 4 of 8 20 s turns); bounded at 0.05 m/s always, 0 of 16 for 0.3 N more
    partner force on the collab suite; in turns only, 0 of 16 for 0.15 N more (docs/learning.md).
    hand_assist_fraction: the share of the partner's horizontal force that the hands add to the
    object through the joint channel (`hand_assist.py`; 0: joint correction zero).
    hand_assist_backward_fraction: if set, the share used instead for the force's component along
    the robot's heading when that component points backwards (the partner pushes the object towards
    the robot, as when the robot walks backwards: the assist would pull the object in)."""

    force_integral_gain: float = 0.0
    integral_limit_mps: float = 0.2
    force_gain: float = 0.02
    force_velocity_limit_mps: float | None = None
    turning_force_velocity_limit_mps: float | None = 0.05
    turning_yaw_rate_radps: float = 0.05
    hand_assist_fraction: float = 0.0
    hand_assist_backward_fraction: float | None = None

    def __post_init__(self) -> None:
        for name in ("force_integral_gain", "integral_limit_mps", "force_gain", "hand_assist_fraction"):
            value = getattr(self, name)
            if not is_finite_nonnegative(value):
                raise ValueError(f"ExpertConfig.{name} must be finite and >= 0, got {value}")
        backward = self.hand_assist_backward_fraction
        if backward is not None and not is_finite_nonnegative(backward):
            raise ValueError(f"ExpertConfig.hand_assist_backward_fraction must be finite and >= 0, got {backward}")
        for name in ("force_velocity_limit_mps", "turning_force_velocity_limit_mps"):
            limit = getattr(self, name)
            if limit is not None and not is_finite_positive(limit):
                raise ValueError(f"ExpertConfig.{name} must be finite and > 0, got {limit}")
        if not is_finite_nonnegative(self.turning_yaw_rate_radps):
            raise ValueError(f"ExpertConfig.turning_yaw_rate_radps must be finite and >= 0, got {self.turning_yaw_rate_radps}")


def expert_command_action(policy_goal: RobotCommand, target: RobotCommand, cfg: ResidualActionConfig) -> np.ndarray:
    """The residual action (33,) whose command correction turns `policy_goal` into `target`.

    Joint part zero; command part (target - goal) / cmd_scale, clipped to [-clip, clip] (a zero
    cmd_scale entry gives 0).
    """
    scale = np.asarray(cfg.cmd_scale, dtype=float)
    delta = target.as_array() - policy_goal.as_array()
    a = np.zeros(ACTION_DIM)
    a[NUM_JOINTS:] = np.divide(delta, scale, out=np.zeros(4), where=scale > 0)
    return clip_array(a, -cfg.clip, cfg.clip)


class PrivilegedExpert:
    """The stateful expert of one episode (`reset` at the episode start)."""

    def __init__(self, cfg: ExpertConfig = ExpertConfig(), action_cfg: ResidualActionConfig = ResidualActionConfig()):
        self.cfg, self.action_cfg = cfg, action_cfg
        self.reset()

    def reset(self) -> None:
        self.integral_mps = np.zeros(2)

    def action(self, policy_goal: RobotCommand, oracle: RobotCommand, force_partner_xy_world_N: np.ndarray,
               root_yaw_rad: float, dt_s: float, hand_jacobians_world: np.ndarray | None = None,
               arm_joint_mask: np.ndarray | None = None,
               residual_stiffness_Nm_per_rad: np.ndarray | None = None) -> np.ndarray:
        """Advance the integral by dt_s (s) and return the expert's residual action (33,).

        oracle: the oracle leader's command now; force_partner_xy_world_N: (2,) the partner's
        horizontal force on the object (world frame, N); root_yaw_rad: the robot's heading.
        hand_jacobians_world (2, 3, 29), arm_joint_mask (29,) and residual_stiffness_Nm_per_rad (29,):
        what the hand assist needs (`hand_assist.py`); required when cfg.hand_assist_fraction > 0.
        """
        f_heading = yaw_rotation_2d(root_yaw_rad).T @ np.asarray(force_partner_xy_world_N, dtype=float)
        if not np.isfinite(f_heading).all():
            f_heading = np.zeros(2)
        lim = self.cfg.integral_limit_mps
        self.integral_mps = clip_array(self.integral_mps + self.cfg.force_integral_gain * f_heading * dt_s, -lim, lim)
        v = self.integral_mps + self.cfg.force_gain * f_heading
        if self.cfg.force_velocity_limit_mps is not None:
            v = clip_array(v, -self.cfg.force_velocity_limit_mps, self.cfg.force_velocity_limit_mps)
        turning_limit = self.cfg.turning_force_velocity_limit_mps
        if turning_limit is not None and abs(oracle.wz_radps) > self.cfg.turning_yaw_rate_radps:
            v = clip_array(v, -turning_limit, turning_limit)
        target = RobotCommand(oracle.vx_mps + v[0], oracle.vy_mps + v[1], oracle.wz_radps, oracle.root_height_m)
        a = expert_command_action(policy_goal, target, self.action_cfg)
        if self.cfg.hand_assist_fraction > 0.0:
            if hand_jacobians_world is None or arm_joint_mask is None or residual_stiffness_Nm_per_rad is None:
                raise ValueError("PrivilegedExpert.action: hand_assist_fraction > 0 needs the hand Jacobians, "
                                 "the arm joint mask and the residual stiffness")
            force_N, share = np.asarray(force_partner_xy_world_N, dtype=float), self.cfg.hand_assist_fraction
            backward = self.cfg.hand_assist_backward_fraction
            if backward is not None and f_heading[0] < 0.0:  # the backward component gets its own share
                force_N = yaw_rotation_2d(root_yaw_rad) @ (np.array([backward, share]) * f_heading)
                share = 1.0
            dq = hand_assist_joint_correction_rad(hand_jacobians_world, force_N, share, arm_joint_mask,
                                                  residual_stiffness_Nm_per_rad)
            scale = self.action_cfg.joint_scale_rad
            joint = dq / scale if scale > 0 else np.zeros(NUM_JOINTS)
            a[:NUM_JOINTS] = clip_array(joint, -self.action_cfg.clip, self.action_cfg.clip)
        return a
