"""Kinematic walk reference: PlaCo's walk pattern generator + a kinematic IK, run open loop.

It turns the velocity command into footsteps (one replan per step), a CoM / ZMP trajectory and a
whole-body posture. The torque QP (`dynamics_qp.py`) tracks these references from the measured
state; this module never sees the measured state except when it re-anchors its plan onto the
measured stance foot (so that drift of the real robot does not accumulate against the plan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import placo

from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.robots import g1 as g1_mod
from hybrid_cola.robots.models import placo_robot

LEFT, RIGHT = placo.HumanoidRobot_Side.left, placo.HumanoidRobot_Side.right


@dataclass
class WalkTargets:
    """References at one instant, world frame (the plan's world = the simulator's world).

    q_posture: joint name -> posture reference (rad); q_posture_rad: the same (29,), in
    `G1Description.joint_names` order.
    """

    t_s: float
    com_pos_m: np.ndarray
    com_vel_mps: np.ndarray
    com_acc_mps2: np.ndarray
    T_world_left: np.ndarray
    T_world_right: np.ndarray
    v_world_left: np.ndarray
    v_world_right: np.ndarray
    R_world_trunk: np.ndarray
    support_left: bool
    support_right: bool
    q_posture: dict[str, float]
    q_posture_rad: np.ndarray


def _yaw_of(T: np.ndarray) -> float:
    return float(np.arctan2(T[1, 0], T[0, 0]))


def _planar(x: float, y: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


class WalkReference:
    """Velocity command -> walking references, via PlaCo's WalkPatternGenerator."""

    def __init__(self, cfg: WBCConfig, q_init_joints_rad: np.ndarray, T_world_start: np.ndarray | None = None):
        self.cfg = cfg
        desc = g1_mod.load_g1()
        self.joint_names = desc.joint_names
        wc = cfg.walk
        self.robot = placo_robot(desc)
        for name, q in zip(desc.joint_names, q_init_joints_rad):
            self.robot.set_joint(name, float(q))
        self.robot.update_kinematics()
        self._joint_q_idx = np.array([self.robot.get_joint_offset(n) for n in self.joint_names])  # rows of state.q

        p = placo.HumanoidParameters()
        p.single_support_duration = wc.single_support_duration_s
        p.single_support_timesteps = wc.single_support_timesteps
        p.double_support_ratio = wc.double_support_ratio
        p.startend_double_support_ratio = wc.startend_double_support_ratio
        p.planned_timesteps = wc.planned_timesteps
        p.walk_com_height = wc.com_height_m
        p.walk_foot_height = wc.foot_height_m
        p.walk_trunk_pitch = wc.trunk_pitch_rad
        p.walk_foot_rise_ratio = 0.2
        p.foot_length = wc.foot_length_m
        p.foot_width = wc.foot_width_m
        p.feet_spacing = wc.feet_spacing_m
        p.zmp_margin = wc.zmp_margin_m
        p.foot_zmp_target_x = 0.0
        p.foot_zmp_target_y = 0.0
        p.walk_max_dtheta = wc.max_dtheta_rad
        p.walk_max_dy = wc.max_dy_m
        p.walk_max_dx_forward = wc.max_dx_forward_m
        p.walk_max_dx_backward = wc.max_dx_backward_m
        self.params = p
        self.step_period_s = wc.single_support_duration_s * (1.0 + wc.double_support_ratio)

        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = cfg.control_dt_s
        self.tasks = placo.WalkTasks()
        self.tasks.initialize_tasks(self.solver, self.robot)
        self.posture_task = self.solver.add_joints_task()
        upper = {n: float(q) for n, q in zip(desc.joint_names, q_init_joints_rad) if not n.split("_")[1] in ("hip", "knee", "ankle")}
        self.posture_task.set_joints(upper)
        self.posture_task.configure("posture", "soft", 1.0)
        # reach_initial_pose takes the left foot's pose: centre the feet on the origin
        T0 = np.eye(4) if T_world_start is None else np.array(T_world_start, dtype=float)
        T0 = T0 @ _planar(0.0, wc.feet_spacing_m / 2.0, 0.0)
        self.tasks.reach_initial_pose(T0, wc.feet_spacing_m, wc.com_height_m, wc.trunk_pitch_rad)
        self.walk = placo.WalkPatternGenerator(self.robot, p)
        self.planner = placo.FootstepsPlannerRepetitive(p)
        self.t_s = 0.0
        self._last_replan_s = 0.0
        self._step_cmd = np.zeros(3)
        self._plan_from_robot(np.zeros(3))

    # -- planning ---------------------------------------------------------------------------------
    def _plan_from_robot(self, step_cmd: np.ndarray) -> None:
        self.planner.configure(float(step_cmd[0]), float(step_cmd[1]), float(step_cmd[2]), self.cfg.walk.planned_steps)
        T_left = placo.flatten_on_floor(self.robot.get_T_world_left())
        T_right = placo.flatten_on_floor(self.robot.get_T_world_right())
        footsteps = self.planner.plan(LEFT, T_left, T_right)
        supports = placo.FootstepsPlanner.make_supports(footsteps, self.t_s, True, self.params.has_double_support(), True)
        self.trajectory = self.walk.plan(supports, self.robot.com_world(), self.t_s)
        self._last_replan_s = self.t_s

    def step_command(self, vx_mps: float, vy_mps: float, wz_radps: float) -> np.ndarray:
        """Per-step displacement [dx, dy, dtheta] for a velocity command in the heading frame."""
        return np.array([vx_mps, vy_mps, wz_radps]) * self.step_period_s

    def re_anchor(self, side, T_world_stance_measured: np.ndarray, with_yaw: bool = False) -> None:
        """Shift the whole plan so that its `side` foot lies on the measured one.

        Translation in x, y only by default (the plan stays on z = 0; the controller adds the ground
        height it sees under the support foot): the measured yaw of a stance foot includes yaw slip,
        and rotating the plan about it would move the other (real, planted) foot off the plan.
        """
        T_plan = np.array(self.trajectory.get_T_world_left(self.t_s) if side == LEFT else self.trajectory.get_T_world_right(self.t_s))
        yaw = _yaw_of(T_world_stance_measured) - _yaw_of(T_plan) if with_yaw else 0.0
        Tm = _planar(T_world_stance_measured[0, 3], T_world_stance_measured[1, 3], _yaw_of(T_plan) + yaw)
        Tp = _planar(T_plan[0, 3], T_plan[1, 3], _yaw_of(T_plan))
        correction = Tm @ np.linalg.inv(Tp)
        if np.linalg.norm(correction[:3, 3]) < 1e-4 and abs(_yaw_of(correction)) < 1e-4:
            return
        self.trajectory.apply_transform(correction)
        self.robot.set_T_world_fbase(correction @ self.robot.get_T_world_fbase())
        self.robot.update_kinematics()

    def advance(self, dt_s: float, vx_mps: float, vy_mps: float, wz_radps: float, com_z_offset_m: float = 0.0,
                com_xy_offset_m: np.ndarray | None = None, T_world_feet_measured: dict | None = None) -> WalkTargets:
        """Advance the plan by `dt_s` with the given command and return the references.

        T_world_feet_measured: optional {"left": (4,4), "right": (4,4)} measured foot poses (or a
        function returning them, called only at a replan); at each replan the plan is shifted onto
        the measured support foot, so that drift does not build up.
        """
        self.t_s += dt_s
        t = self.t_s
        step_cmd = self.step_command(vx_mps, vy_mps, wz_radps)
        # replan once per step, right after lift-off: a replan restarts the swing from its start,
        # which is harmless only while the swing foot is still there
        traj0 = self.trajectory
        early_swing = (not traj0.support_is_both(t)) and t - traj0.get_part_t_start(t) < 0.15 * self.cfg.walk.single_support_duration_s
        if early_swing and self.walk.can_replan_supports(traj0, t) and t - self._last_replan_s > 0.5 * self.step_period_s:
            if T_world_feet_measured is not None:
                feet = T_world_feet_measured() if callable(T_world_feet_measured) else T_world_feet_measured
                support = traj0.support_side(t)
                self.re_anchor(support, feet["left" if support == LEFT else "right"])
            self.planner.configure(float(step_cmd[0]), float(step_cmd[1]), float(step_cmd[2]), self.cfg.walk.planned_steps)
            supports = self.walk.replan_supports(self.planner, self.trajectory, t, self._last_replan_s)
            self.trajectory = self.walk.replan(supports, self.trajectory, t)
            self._last_replan_s = t
        traj = self.trajectory
        self.tasks.update_tasks_from_trajectory(traj, t)
        both = bool(traj.support_is_both(t))
        support_side = None if both else traj.support_side(t)
        v_feet = {LEFT: np.zeros(3), RIGHT: np.zeros(3)}
        if not both:
            swing = RIGHT if support_side == LEFT else LEFT
            v_feet[swing] = np.array(traj.get_v_world_foot(swing, t), dtype=float)
        com = np.array(traj.get_p_world_CoM(t), dtype=float)
        com[2] += com_z_offset_m
        if com_xy_offset_m is not None:
            com[:2] += com_xy_offset_m
        self.tasks.com_task.target_world = com
        self.solver.solve(True)
        self.robot.update_kinematics()
        q_post_rad = np.asarray(self.robot.state.q, dtype=float)[self._joint_q_idx]
        q_post = dict(zip(self.joint_names, q_post_rad.tolist()))
        return WalkTargets(
            t_s=t,
            com_pos_m=com,
            com_vel_mps=np.array(traj.get_v_world_CoM(t), dtype=float),
            com_acc_mps2=np.array(traj.get_a_world_CoM(t), dtype=float),
            T_world_left=np.array(traj.get_T_world_left(t)),
            T_world_right=np.array(traj.get_T_world_right(t)),
            v_world_left=v_feet[LEFT],
            v_world_right=v_feet[RIGHT],
            R_world_trunk=np.array(traj.get_R_world_trunk(t)),
            support_left=both or support_side == LEFT,
            support_right=both or support_side == RIGHT,
            q_posture=q_post,
            q_posture_rad=q_post_rad,
        )
