"""Kinematic walk reference: PlaCo's walk pattern generator + a kinematic IK, run open loop.

It turns the velocity command (its preview, `command_preview.py`) into footsteps (one replan per
step), a CoM / ZMP trajectory and a whole-body posture. The torque QP (`dynamics_qp.py`) tracks
these references from the measured state; this module never sees the measured state except when
it re-anchors its plan onto the measured stance foot (so that drift of the real robot does not
accumulate against the plan).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import placo

from hybrid_cola.controllers.wbc.command_preview import CommandPreview
from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.controllers.wbc.footstep_edits import LEFT, RIGHT, keep_feet_apart, shift_swing_landing
from hybrid_cola.controllers.wbc.support_polygon import depth_inside_m, double_support_hull_xy, lipm_omega_per_s
from hybrid_cola.controllers.wbc.swing_tracking import SwingLandingTracker
from hybrid_cola.mathutil import clamp, yaw_of
from hybrid_cola.robots import g1 as g1_mod
from hybrid_cola.robots.models import placo_robot

# PlaCo's reach_initial_pose perturbs the configuration with C rand() draws before its IK iterations,
# so its result varies by ~1e-15 with whatever else in the process drew from rand() (a Ray or torch
# thread). Snapped to this grid (rad, m), the initial pose is a function of its inputs alone.
INITIAL_POSE_GRID = 1e-10


def snapped_configuration(q_pin: np.ndarray) -> np.ndarray:
    """q (36,) rounded to INITIAL_POSE_GRID, its base quaternion (x, y, z, w) renormalised."""
    q = np.round(q_pin / INITIAL_POSE_GRID) * INITIAL_POSE_GRID
    q[3:7] /= np.linalg.norm(q[3:7])
    return q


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


def cubic_blend(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, duration_s: float, t_s: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic from (p0, v0) at t = 0 to (p1, zero velocity) at duration_s: (position, velocity,
    acceleration) at t_s (held at p1 after duration_s). Arrays of one shape (e.g. (3,))."""
    p0, v0, p1 = (np.asarray(x, dtype=float) for x in (p0, v0, p1))
    if duration_s <= 0.0 or t_s >= duration_s:
        return p1.copy(), np.zeros_like(p1), np.zeros_like(p1)
    T, t = float(duration_s), max(float(t_s), 0.0)
    # p(t) = p0 + v0 t + a2 t^2 + a3 t^3 with p(T) = p1, p'(T) = 0
    d = p1 - p0 - v0 * T
    a2 = (3.0 * d + v0 * T) / T**2
    a3 = (-2.0 * d - v0 * T) / T**3
    return p0 + v0 * t + a2 * t**2 + a3 * t**3, v0 + 2.0 * a2 * t + 3.0 * a3 * t**2, 2.0 * a2 + 6.0 * a3 * t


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
        p.foot_zmp_target_x = wc.foot_zmp_target_x_m
        p.foot_zmp_target_y = 0.0
        slack = wc.box_clip_slack if wc.step_clip == "box" else 1.0
        p.walk_max_dtheta = wc.max_dtheta_rad * slack
        p.walk_max_dy = wc.max_dy_m * slack
        p.walk_max_dx_forward = wc.max_dx_forward_m * slack
        p.walk_max_dx_backward = wc.max_dx_backward_m * slack
        self.params = p
        self.fast_gait = False  # the single support of `walk.fast_single_support_duration_s`

        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.enable_velocity_limits(True)
        self.solver.dt = cfg.control_dt_s
        self.tasks = placo.WalkTasks()
        self.tasks.initialize_tasks(self.solver, self.robot)
        self.posture_task = self.solver.add_joints_task()
        upper = {n: float(q) for n, q in zip(desc.joint_names, q_init_joints_rad) if n.split("_")[1] not in ("hip", "knee", "ankle")}
        self.posture_task.set_joints(upper)
        self.posture_task.configure("posture", "soft", 1.0)
        # reach_initial_pose takes the left foot's pose: centre the feet on the origin
        T0 = np.eye(4) if T_world_start is None else np.array(T_world_start, dtype=float)
        T0 = T0 @ _planar(0.0, wc.feet_spacing_m / 2.0, 0.0)
        self.tasks.reach_initial_pose(T0, wc.feet_spacing_m, wc.com_height_m, wc.trunk_pitch_rad)
        self.robot.state.q = snapped_configuration(np.array(self.robot.state.q, dtype=float))
        self.robot.update_kinematics()
        self.walk = placo.WalkPatternGenerator(self.robot, p)
        self.planner = placo.FootstepsPlannerRepetitive(p)
        self.t_s = 0.0
        self._last_replan_s = 0.0
        self.plans_made = 0  # footstep plans made from the command: the first, each replan, each leaving of standing
        self.swing_tracker = SwingLandingTracker(cfg.walk)
        self.plan_omega_per_s = lipm_omega_per_s(wc.com_height_m)  # the plan's capture points are at this omega
        self.command_preview = CommandPreview(cfg.command_preview, (cfg.min_vx_mps, -cfg.max_vy_mps, -cfg.max_wz_radps),
                                              (cfg.max_vx_mps, cfg.max_vy_mps, cfg.max_wz_radps))
        self.standing = False
        self._stand: dict | None = None  # frozen feet and the CoM blend while standing
        self._nonzero_command_s = -np.inf  # time of the last non-zero command (an episode starts standing)
        self._plan_from_robot(np.zeros(3))

    # -- planning ---------------------------------------------------------------------------------
    def _plan_from_robot(self, step_cmd: np.ndarray, flying_side=LEFT, com_world_m: np.ndarray | None = None) -> None:
        """A new plan from the kinematic robot's feet and CoM (or `com_world_m` (3,)), at rest, at self.t_s.
        RuntimeError when PlaCo finds no CoM trajectory."""
        self._configure_planner(step_cmd)
        T_left = placo.flatten_on_floor(self.robot.get_T_world_left())
        T_right = placo.flatten_on_floor(self.robot.get_T_world_right())
        footsteps = self.planner.plan(flying_side, T_left, T_right)
        supports = placo.FootstepsPlanner.make_supports(footsteps, self.t_s, True, self.params.has_double_support(), True)
        keep_feet_apart(supports, self.cfg.walk)
        com = self.robot.com_world() if com_world_m is None else np.asarray(com_world_m, dtype=float)
        self.trajectory = self.walk.plan(supports, com, self.t_s)
        self._last_replan_s = self.t_s
        self.plans_made += 1

    def _update_gait_timing(self, vx_mps: float) -> bool:
        """Switch to the fast gait's single support at a planned forward speed >= `walk.fast_vx_mps` and
        back below `walk.fast_vx_exit_mps`; True when the timing changed (the next replan plans
        with it: the step in progress keeps its own)."""
        wc = self.cfg.walk
        fast = vx_mps >= wc.fast_vx_mps or (self.fast_gait and vx_mps >= wc.fast_vx_exit_mps)
        if fast == self.fast_gait:
            return False
        self.fast_gait = fast
        ss = wc.fast_single_support_duration_s if fast else wc.single_support_duration_s
        self.params.single_support_duration = ss
        return True

    @property
    def step_period_s(self) -> float:
        """Single plus double support of the timing the next plans use (s)."""
        return self.params.single_support_duration * (1.0 + self.cfg.walk.double_support_ratio)

    def clip_step(self, step: np.ndarray) -> np.ndarray:
        """The step [dx m, dy m, dtheta rad] (3,) as the planner will take it with `walk.step_clip`
        "box": each component within its limit (PlaCo's own clip leaves such a step alone);
        "conic": unchanged here (PlaCo clips it)."""
        wc = self.cfg.walk
        step = np.asarray(step, dtype=float).copy()
        if wc.step_clip == "box":
            step[0] = clamp(step[0], -wc.max_dx_backward_m, wc.max_dx_forward_m)
            step[1] = clamp(step[1], -wc.max_dy_m, wc.max_dy_m)
            step[2] = clamp(step[2], -wc.max_dtheta_rad, wc.max_dtheta_rad)
        return step

    def _configure_planner(self, step_cmd: np.ndarray) -> None:
        dx, dy, dtheta = (float(v) for v in self.clip_step(step_cmd))
        self.planner.configure(dx, dy, dtheta, self.cfg.walk.planned_steps)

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
        yaw = yaw_of(T_world_stance_measured) - yaw_of(T_plan) if with_yaw else 0.0
        Tm = _planar(T_world_stance_measured[0, 3], T_world_stance_measured[1, 3], yaw_of(T_plan) + yaw)
        Tp = _planar(T_plan[0, 3], T_plan[1, 3], yaw_of(T_plan))
        correction = Tm @ np.linalg.inv(Tp)
        if np.linalg.norm(correction[:3, 3]) < 1e-4 and abs(yaw_of(correction)) < 1e-4:
            return
        self.trajectory.apply_transform(correction)
        self.robot.set_T_world_fbase(correction @ self.robot.get_T_world_fbase())
        self.robot.update_kinematics()

    # -- standing -----------------------------------------------------------------------------------
    def is_zero_command(self, vx_mps: float, vy_mps: float, wz_radps: float) -> bool:
        """A command that the standing mode treats as zero (`StandConfig` thresholds)."""
        st = self.cfg.stand
        return max(abs(vx_mps), abs(vy_mps)) <= st.max_speed_mps and abs(wz_radps) <= st.max_yaw_rate_radps

    def support_hull_xy(self, T_world_left: np.ndarray, T_world_right: np.ndarray) -> np.ndarray:
        """Double-support polygon (K, 2) of two foot poses, with the walk's foot size."""
        wc = self.cfg.walk
        return double_support_hull_xy(T_world_left, T_world_right, 0.5 * wc.foot_length_m, 0.5 * wc.foot_width_m)

    def _feet_side_by_side(self, T_left: np.ndarray, T_right: np.ndarray) -> bool:
        """Both feet at the walk's spacing, level with each other and parallel (a standing stance)."""
        yaw_left, yaw_right = yaw_of(T_left), yaw_of(T_right)
        c, s_ = np.cos(yaw_left), np.sin(yaw_left)
        d = np.array([[c, s_], [-s_, c]]) @ (T_left[:2, 3] - T_right[:2, 3])  # right -> left, left foot frame
        dyaw = np.arctan2(np.sin(yaw_left - yaw_right), np.cos(yaw_left - yaw_right))
        return abs(d[0]) < 0.03 and abs(d[1] - self.cfg.walk.feet_spacing_m) < 0.03 and abs(dyaw) < 0.05

    def _enter_standing(self, t: float) -> None:
        traj = self.trajectory
        T_left, T_right = np.array(traj.get_T_world_left(t)), np.array(traj.get_T_world_right(t))
        yaw_left, yaw_right = yaw_of(T_left), yaw_of(T_right)
        yaw = np.arctan2(np.sin(yaw_left) + np.sin(yaw_right), np.cos(yaw_left) + np.cos(yaw_right))
        com0 = np.array(traj.get_p_world_CoM(t), dtype=float)
        com1 = com0.copy()
        com1[:2] = 0.5 * (T_left[:2, 3] + T_right[:2, 3])
        self._stand = {"T_left": T_left, "T_right": T_right, "t0": t, "R_trunk": np.array(traj.get_R_world_trunk(t)),
                       "com0": com0,
                       "vcom0": np.array(traj.get_v_world_CoM(t), dtype=float), "com1": com1, "yaw": yaw,
                       "hull": self.support_hull_xy(T_left, T_right)}
        self.standing = True

    def _leave_standing(self, step_cmd: np.ndarray, dcm_world_xy: np.ndarray | None) -> None:
        """Start walking from the standing pose: a plan from the kinematic robot at rest, with a
        short start double support (`stand.start_ds_ratio`). Started by a capture point outside
        the polygon, the first step is by the foot on its side, towards the capture point."""
        flying = LEFT
        ratio, start_ratio = self.params.startend_double_support_ratio, self.cfg.stand.start_ds_ratio
        st = self._stand
        if dcm_world_xy is not None and depth_inside_m(dcm_world_xy, st["hull"]) < self.cfg.stand.exit_margin_m:
            mid = 0.5 * (st["T_left"][:2, 3] + st["T_right"][:2, 3])
            left_dir = st["T_left"][:2, 3] - mid
            flying = LEFT if float(np.dot(np.asarray(dcm_world_xy) - mid, left_dir)) >= 0.0 else RIGHT
            step_cmd = step_cmd + self._heading_step_offset(np.asarray(dcm_world_xy) - mid, st["yaw"],
                                                            self.cfg.stand.capture_step_gain)
        centre = np.array(self.robot.com_world(), dtype=float)
        centre[:2] = 0.5 * (st["T_left"][:2, 3] + st["T_right"][:2, 3])
        attempts = ((None, start_ratio), (centre, start_ratio), (centre, ratio))
        try:
            for k, (com, attempt_ratio) in enumerate(attempts):
                self.params.startend_double_support_ratio = attempt_ratio
                try:
                    self._plan_from_robot(step_cmd, flying, com)
                    break
                except RuntimeError:  # PlaCo's CoM MPC found no trajectory from there
                    if k == len(attempts) - 1:
                        raise
        finally:
            self.params.startend_double_support_ratio = ratio
        self.standing = False
        self._stand = None

    def _heading_step_offset(self, error_world_xy: np.ndarray, yaw_rad: float, gain: float | None = None) -> np.ndarray:
        """[dx, dy, 0]: `gain` (default `walk.step_dcm_gain`) x a world-frame capture-point error
        (its norm less `walk.step_dcm_deadband_m`), in the heading frame `yaw_rad`."""
        c, s_ = np.cos(yaw_rad), np.sin(yaw_rad)
        e = np.array([[c, s_], [-s_, c]]) @ np.asarray(error_world_xy, dtype=float)
        norm = float(np.linalg.norm(e))
        dead = self.cfg.walk.step_dcm_deadband_m
        e = e * (max(norm - dead, 0.0) / norm) if norm > 1e-12 else e
        return np.array([e[0], e[1], 0.0]) * (self.cfg.walk.step_dcm_gain if gain is None else gain)

    def _standing_targets(self, t: float, com_z_offset_m: float, com_xy_offset_m: np.ndarray | None) -> WalkTargets:
        st = self._stand
        com, vcom, acom = cubic_blend(st["com0"], st["vcom0"], st["com1"], self.cfg.stand.com_blend_s, t - st["t0"])
        com = com.copy()
        com[2] += com_z_offset_m
        if com_xy_offset_m is not None:
            com[:2] += com_xy_offset_m
        self.tasks.update_tasks(st["T_left"], st["T_right"], com, st["R_trunk"])
        self.solver.solve(True)
        self.robot.update_kinematics()
        q_post_rad = np.asarray(self.robot.state.q, dtype=float)[self._joint_q_idx]
        zeros = np.zeros(3)
        return WalkTargets(t_s=t, com_pos_m=com, com_vel_mps=vcom, com_acc_mps2=acom,
                           T_world_left=st["T_left"].copy(), T_world_right=st["T_right"].copy(),
                           v_world_left=zeros, v_world_right=zeros.copy(), R_world_trunk=st["R_trunk"].copy(),
                           support_left=True, support_right=True,
                           q_posture=dict(zip(self.joint_names, q_post_rad.tolist())), q_posture_rad=q_post_rad)

    def _capture_point_error_xy(self, traj, t: float, dcm_world_xy: np.ndarray) -> np.ndarray:
        """The measured capture point (2,) less the plan `traj`'s at t (2,), m."""
        return np.asarray(dcm_world_xy, dtype=float) - np.asarray(traj.get_p_world_DCM(t, self.plan_omega_per_s), dtype=float)

    def _track_swing_landing(self, traj, t: float, dt_s: float, swing, support_side, dcm_world_xy: np.ndarray,
                             T_feet: dict, v_feet: dict) -> None:
        """Move the swing foot's target (T_feet, v_feet: side -> (4, 4), (3,), edited in place, and
        the IK's foot task) by `SwingLandingTracker` for the measured capture point (2,)."""
        error = self._capture_point_error_xy(traj, t, dcm_world_xy)
        t_end = traj.get_part_t_end(t)
        landing = np.array(traj.get_T_world_left(t_end) if swing == LEFT else traj.get_T_world_right(t_end))
        offset, rate = self.swing_tracker.update(t, traj.get_part_t_start(t), t_end, error, self.plan_omega_per_s,
                                                 T_feet[support_side], landing, swing == LEFT, dt_s)
        T_feet[swing][:2, 3] += offset
        v_feet[swing][:2] += rate
        task = self.tasks.left_foot_task if swing == LEFT else self.tasks.right_foot_task
        task.T_world_frame = T_feet[swing]

    def advance(self, dt_s: float, vx_mps: float, vy_mps: float, wz_radps: float, com_z_offset_m: float = 0.0,
                com_xy_offset_m: np.ndarray | None = None, T_world_feet_measured: dict | None = None,
                dcm_world_xy: np.ndarray | None = None, pendulum_height_m: float | None = None) -> WalkTargets:
        """Advance the plan by `dt_s` with the given command and return the references. The steps and
        the gait timing are planned for the command's preview (`command_preview.py`).

        T_world_feet_measured: optional {"left": (4,4), "right": (4,4)} measured foot poses (or a
        function returning them, called only at a replan); at each replan the plan is shifted onto
        the measured support foot, so that drift does not build up.
        dcm_world_xy: the measured capture point (2,) m; with `cfg.stand.enabled`, a zero command
        (for `stand.enter_after_s` since the last non-zero one) in a double support with the feet
        side by side and the capture point inside the polygon starts the standing mode (no steps),
        which ends at a non-zero command or when the capture point leaves the polygon. None: the
        standing mode is not entered.
        pendulum_height_m: the CoM height above the ground that the next plans' CoM trajectory is
            computed for (the commanded one: a crouched walk has a faster pendulum); None: the
            walk's `com_height_m`. The CoM reference height itself is com_height_m + com_z_offset_m.
        """
        planned_cmd = self.command_preview.update(np.array([vx_mps, vy_mps, wz_radps]), dt_s)
        new_generator = self._update_gait_timing(float(planned_cmd[0]))
        if pendulum_height_m is not None and abs(pendulum_height_m - self.params.walk_com_height) > 0.01:
            self.params.walk_com_height = float(pendulum_height_m)
            new_generator = True
        if new_generator:
            # PlaCo's generator keeps a copy of the parameters: a new one plans with the new ones
            self.walk = placo.WalkPatternGenerator(self.robot, self.params)
        self.t_s += dt_s
        t = self.t_s
        step_cmd = self.step_command(*planned_cmd)
        zero = self.is_zero_command(vx_mps, vy_mps, wz_radps)
        if not zero:
            self._nonzero_command_s = t
        if self.standing:
            dcm_out = dcm_world_xy is not None and depth_inside_m(dcm_world_xy, self._stand["hull"]) < self.cfg.stand.exit_margin_m
            if zero and not dcm_out:
                return self._standing_targets(t, com_z_offset_m, com_xy_offset_m)
            self._leave_standing(step_cmd, dcm_world_xy)
        elif (self.cfg.stand.enabled and zero and dcm_world_xy is not None and self.trajectory.support_is_both(t)
              and t - self._nonzero_command_s >= self.cfg.stand.enter_after_s):
            T_left, T_right = np.array(self.trajectory.get_T_world_left(t)), np.array(self.trajectory.get_T_world_right(t))
            if (self._feet_side_by_side(T_left, T_right)
                    and depth_inside_m(dcm_world_xy, self.support_hull_xy(T_left, T_right)) >= self.cfg.stand.enter_margin_m):
                self._enter_standing(t)
                return self._standing_targets(t, com_z_offset_m, com_xy_offset_m)
        # replan once per step, right after lift-off: a replan restarts the swing from its start,
        # which is harmless only while the swing foot is still there
        traj0 = self.trajectory
        early_swing = (not traj0.support_is_both(t)) and t - traj0.get_part_t_start(t) < 0.15 * self.params.single_support_duration
        if early_swing and self.walk.can_replan_supports(traj0, t) and t - self._last_replan_s > 0.5 * self.step_period_s:
            if T_world_feet_measured is not None:
                feet = T_world_feet_measured() if callable(T_world_feet_measured) else T_world_feet_measured
                support = traj0.support_side(t)
                self.re_anchor(support, feet["left" if support == LEFT else "right"])
            error = None
            if dcm_world_xy is not None:
                error = self._capture_point_error_xy(self.trajectory, t, dcm_world_xy)
            if error is not None and self.cfg.walk.step_dcm_gain > 0.0:
                step_cmd = step_cmd + self._heading_step_offset(error, yaw_of(np.array(self.trajectory.get_T_world_left(t))))
            self._configure_planner(step_cmd)
            supports = self.walk.replan_supports(self.planner, self.trajectory, t, self._last_replan_s)
            if error is not None and self.cfg.walk.swing_dcm_gain > 0.0:
                shift_swing_landing(supports, error, self.cfg.walk)
            keep_feet_apart(supports, self.cfg.walk)
            self.trajectory = self.walk.replan(supports, self.trajectory, t)
            self._last_replan_s = t
            self.plans_made += 1
        traj = self.trajectory
        self.tasks.update_tasks_from_trajectory(traj, t)
        both = bool(traj.support_is_both(t))
        support_side = None if both else traj.support_side(t)
        v_feet = {LEFT: np.zeros(3), RIGHT: np.zeros(3)}
        T_feet = {LEFT: np.array(traj.get_T_world_left(t)), RIGHT: np.array(traj.get_T_world_right(t))}
        if not both:
            swing = RIGHT if support_side == LEFT else LEFT
            v_feet[swing] = np.array(traj.get_v_world_foot(swing, t), dtype=float)
            if self.cfg.walk.swing_track_gain > 0.0 and dcm_world_xy is not None:
                self._track_swing_landing(traj, t, dt_s, swing, support_side, dcm_world_xy, T_feet, v_feet)
        com = np.array(traj.get_p_world_CoM(t), dtype=float)
        com[2] = self.cfg.walk.com_height_m + com_z_offset_m  # the plan's own height is its pendulum's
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
            T_world_left=T_feet[LEFT],
            T_world_right=T_feet[RIGHT],
            v_world_left=v_feet[LEFT],
            v_world_right=v_feet[RIGHT],
            R_world_trunk=np.array(traj.get_R_world_trunk(t)),
            support_left=both or support_side == LEFT,
            support_right=both or support_side == RIGHT,
            q_posture=q_post,
            q_posture_rad=q_post_rad,
        )
