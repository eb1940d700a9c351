"""The controller interface: what a controller may observe and what it may command.

Every controller (locomotion, admittance, teacher, student, ...) drives the same QP WBC through its
command channel `[vx, vy, wz, root height]` (+ a hand offset) and may add a joint-target residual.
What it may observe is split by type, so that no controller can read what it should not:

- `Proprioception`: joint positions/velocities, root orientation, gyro, gravity in the root frame,
  the previous WBC joint targets and torques (what the real G1 measures);
- `WristFT`: the simulated wrist force/torque sensors (the real G1 has none);
- `Privileged`: object and partner state (simulation only: teacher and oracle).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hybrid_cola.types import RobotCommand


@dataclass(frozen=True)
class Proprioception:
    """Robot-only measurements at one control tick.

    joint_pos_rad, joint_vel_radps: (29,) in `robots.g1` joint order.
    quat_world_root_wxyz: (4,) pelvis orientation. gyro_root_radps: (3,) pelvis angular velocity
    in the pelvis frame. gravity_root: (3,) unit gravity direction in the pelvis frame.
    joint_target_rad: (29,) the WBC's joint targets (posture reference) at the previous tick.
    joint_torque_Nm: (29,) the torques commanded at the previous tick (before the motors' clamp).
    joint_torque_applied_Nm: (29,) the torques the motors applied in the last physics step (the
        clamped command: what a real robot reads from its motor currents).
    base_pos_world_m, base_lin_vel_world_mps: (3,) pelvis position and linear velocity from the
        state estimator (here the simulator's; a real G1 fuses leg odometry and the IMU).
    """

    t_s: float
    joint_pos_rad: np.ndarray
    joint_vel_radps: np.ndarray
    quat_world_root_wxyz: np.ndarray
    gyro_root_radps: np.ndarray
    gravity_root: np.ndarray
    joint_target_rad: np.ndarray
    joint_torque_Nm: np.ndarray
    joint_torque_applied_Nm: np.ndarray
    base_pos_world_m: np.ndarray
    base_lin_vel_world_mps: np.ndarray


@dataclass(frozen=True)
class WristFT:
    """External wrench on each hand from the simulated wrist F/T sensors, world frame (6,) each."""

    wrench_left_world: np.ndarray
    wrench_right_world: np.ndarray


@dataclass(frozen=True)
class Privileged:
    """Simulation-only state: object and partner (world frame)."""

    object_pos_world_m: np.ndarray
    object_rot_world: np.ndarray
    object_vel_world_mps: np.ndarray
    object_angvel_world_radps: np.ndarray
    object_mass_kg: float
    partner_vel_cmd_object_mps: np.ndarray
    partner_yaw_rate_cmd_radps: float
    partner_end_height_cmd_m: float
    partner_force_world_N: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the partner's force on the object
    # the pelvis's true position (3,) and orientation (4,) wxyz, the frame the object state is seen from
    # (None: the Proprioception's, which is an estimate)
    robot_base_pos_world_m: np.ndarray | None = None
    robot_quat_world_wxyz: np.ndarray | None = None


@dataclass(frozen=True)
class Observation:
    """What the episode hands a controller. `goal` is the goal command (zero for a follower)."""

    proprio: Proprioception
    goal: RobotCommand
    wrist_ft: WristFT | None = None
    privileged: Privileged | None = None


@dataclass(frozen=True)
class Action:
    """What a controller returns to the WBC.

    command: the WBC command. hand_offset_trunk_m: (3,) shift of both hand targets (trunk frame, m).
    dq_residual_rad: (29,) joint-target correction. hand_wrench_world: the hand load the WBC is told,
    side -> (6,) [force N, torque N m] on the hand, world frame (what the controller measured or
    estimated); None tells the WBC nothing (zero load).
    """

    command: RobotCommand
    hand_offset_trunk_m: np.ndarray | None = None
    dq_residual_rad: np.ndarray | None = None
    hand_wrench_world: dict[str, np.ndarray] | None = None


class Controller(Protocol):
    """A controller on top of the QP WBC.

    command_preview: the WBC's step planner plans for the command's extrapolation
    (`controllers/wbc/command_preview.py`): True for a command that is a plan (a goal, the partner's
    commanded motion), False for one that closes a loop through the measured force or the robot's
    state, where the extrapolation would add a derivative gain to that loop.
    """

    name: str
    needs_wrist_ft: bool
    needs_privileged: bool
    command_preview: bool

    def reset(self) -> None: ...

    def act(self, obs: Observation) -> Action: ...


@dataclass
class GoalFollowingController:
    """`wbc`: the QP WBC alone, given the goal command as it is.

    In the `walk` suite the goal is the sampled command; in the `carry` suite it is the partner's
    commanded motion (an oracle leader: a ceiling for the controllers that must infer it). The WBC
    is told the hand load read by the wrist F/T sensors.
    """

    name: str = "wbc"
    needs_wrist_ft: bool = True
    needs_privileged: bool = False
    command_preview: bool = True

    def reset(self) -> None:
        return None

    def act(self, obs: Observation) -> Action:
        ft = obs.wrist_ft
        load = None if ft is None else {"left": ft.wrench_left_world, "right": ft.wrench_right_world}
        return Action(command=obs.goal, hand_wrench_world=load)
