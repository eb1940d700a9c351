"""Torque-level QP on the measured state (PlaCo `DynamicsSolver`).

Decision variables: joint accelerations and the stance feet's contact wrenches (torques are the
equation of motion's linear expression in them). Tasks: CoM (with reference velocity and
acceleration), trunk orientation, swing foot (soft), stance feet (hard, held where they touched
down, with planar unilateral contacts), hands (soft), posture (weak). A known hand load enters the
equation of motion as a known generalised force, so the QP balances it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import placo

from hybrid_cola.controllers.wbc.config import QPGains
from hybrid_cola.controllers.wbc.walk_reference import WalkTargets
from hybrid_cola.mathutil import clamp
from hybrid_cola.robots.g1 import BASE_LINK, EXTRA_FRAMES, SIDES, SOLE_CORNER_FRAMES

# Sole corners (4, 3) in the foot frame: the `{side}_sole_*` frames of robots/g1.py (the URDF's
# contact spheres' lowest points) less the foot frame's offset; the same for both sides.
SOLE_CORNERS_FOOT_M = np.round(np.array([EXTRA_FRAMES[f"left_{c}"][1] for c in SOLE_CORNER_FRAMES])
                               - np.array(EXTRA_FRAMES["left_foot"][1]), 6)


def sole_ground_height_m(T_world_foot: np.ndarray) -> float:
    """Ground height under a foot that touches down: the lowest sole corner (m).

    At a heel- or toe-first touchdown the foot frame (sole centre) is above the ground; the lowest
    corner is on it.
    """
    corners = T_world_foot[:3, :3] @ SOLE_CORNERS_FOOT_M.T + T_world_foot[:3, 3:4]
    return float(np.min(corners[2]))


class QPFailure(RuntimeError):
    """No torques at this tick: the QP and every fallback failed, or the torques are not finite."""


# The levels `DynamicsQP.solve` goes through, in order, until one gives finite torques.
_ZERO3 = np.zeros(3)  # a zero velocity target (never written to)
SOLVE_LEVELS = (
    "nominal",        # stance feet as hard tasks, torque limits on
    "soft_stance",    # stance feet as soft tasks of weight gains.fallback_stance_weight
    "no_torque_limits",  # soft stance, no torque limits in the QP; torques clipped to the limits after
    "joint_pd",       # no QP: joint PD to the posture reference, clipped to the limits
)


@dataclass
class HandTargets:
    """Hand targets relative to the trunk and the measured external wrench on each hand.

    T_trunk_hand: side -> (4, 4) pose target in the trunk (torso) frame, so that holding the
    object never fights the balance tasks. wrench_ext_world: side -> (6,) [force N, torque N m]
    applied BY the environment ON the hand, expressed in the world frame.
    """

    T_trunk_hand: dict[str, np.ndarray]
    wrench_ext_world: dict[str, np.ndarray]
    force_body_world_N: np.ndarray | None = None  # (3,) unknown-force estimate, acting at `force_body_frame`
    force_body_frame: str = "trunk"


class DynamicsQP:
    """The torque QP; `solve` is called once per control tick after `set_state`."""

    def __init__(self, robot: placo.HumanoidRobot, gains: QPGains, dt_s: float, joint_names: tuple[str, ...]):
        self.robot = robot
        self.gains = gains
        self.joint_names = joint_names
        s = placo.DynamicsSolver(robot)
        s.dt = dt_s
        s.mask_fbase(False)
        s.enable_torque_limits(True)
        s.torque_cost = gains.torque_cost
        self.solver = s
        self._pin_model = robot.model  # `robot.model` copies the Pinocchio model: read once
        self._pin_data = self._pin_model.createData()
        self._nv = int(self._pin_model.nv)
        g = gains
        robot.update_kinematics()

        # the CoM's horizontal and vertical axes as two tasks: they are damped differently (QPGains)
        self.com_xy_task = self._add_com_task("com_xy", "xy", g.com_kd)
        self.com_z_task = self._add_com_task("com_z", "z", g.com_z_kd)

        self.trunk_task = s.add_orientation_task("trunk", np.eye(3))
        self.trunk_task.configure("trunk", "soft", g.trunk_weight)
        self.trunk_task.kp, self.trunk_task.kd = g.trunk_kp, g.trunk_kd
        self.pelvis_yaw_task = None
        if g.pelvis_yaw_weight > 0.0:
            self.pelvis_yaw_task = s.add_orientation_task(BASE_LINK, np.eye(3))
            self.pelvis_yaw_task.configure("pelvis_yaw", "soft", g.pelvis_yaw_weight)
            self.pelvis_yaw_task.kp, self.pelvis_yaw_task.kd = g.pelvis_yaw_kp, g.pelvis_yaw_kd
            self.pelvis_yaw_task.mask.set_axises("z", "world")

        self.foot_tasks, self.contacts = {}, {}
        for side in SIDES:
            frame = f"{side}_foot"
            task = s.add_frame_task(frame, robot.get_T_world_frame(frame))
            task.configure(frame, "soft", g.swing_weight, g.swing_weight)
            self.foot_tasks[side], self.contacts[side] = task, self._add_foot_contacts(side, task)
        self.stance = {side: True for side in SIDES}
        self.liftoffs = 0  # stance -> swing switches: the steps taken
        self.dt_s = dt_s
        self._late_s = {side: 0.0 for side in SIDES}
        self.T_world_stance = {side: robot.get_T_world_frame(f"{side}_foot") for side in SIDES}
        for side in SIDES:
            self._set_stance(side, True)

        self.hand_tasks = {}
        for side in SIDES:
            frame = f"{side}_hand"
            T_trunk_hand = np.linalg.inv(robot.get_T_world_frame("trunk")) @ robot.get_T_world_frame(frame)
            task = s.add_relative_frame_task("trunk", frame, T_trunk_hand)
            task.configure(frame, "soft", g.hand_position_weight, g.hand_orientation_weight)
            task.position().kp, task.position().kd = g.hand_kp, g.hand_kd
            task.orientation().kp, task.orientation().kd = g.hand_kp, g.hand_kd
            self.hand_tasks[side] = task

        # tan of the slope deadband and limit (ground_rise runs at every swing tick)
        self._terrain_rise_deadband_limit = (np.tan(np.deg2rad(g.terrain_deadband_deg)),
                                             np.tan(np.deg2rad(g.terrain_max_deg)))
        self.posture_task = s.add_joints_task()
        self.posture_task.configure("posture", "soft", g.posture_weight)
        self.posture_task.kp, self.posture_task.kd = g.posture_kp, g.posture_kd
        self.posture_weight = g.posture_weight
        self.slope_sensed_s = 0.0  # how long ground_rise() has been non-zero without a break
        self.effort_limits_Nm = np.asarray(self._pin_model.effortLimit, dtype=float)[6:]
        self.level_counts = {level: 0 for level in SOLVE_LEVELS}  # ticks solved at each level
        self.last_level = SOLVE_LEVELS[0]

    def _add_com_task(self, name: str, axes: str, kd: float):
        task = self.solver.add_com_task(self.robot.com_world())
        task.mask.set_axises(axes)
        task.configure(name, "soft", 1.0)
        task.kp, task.kd = self.gains.com_kp, kd
        return task

    def _add_foot_contacts(self, side: str, foot_task) -> list:
        """The contact(s) of one foot (`gains.contact_model`): one planar contact on the foot task,
        or a point contact at each sole corner (a position task of zero weight gives its Jacobian)."""
        g, s = self.gains, self.solver
        if g.contact_model == "planar":
            contact = s.add_planar_contact(foot_task)
            contact.length, contact.width = g.contact_length_m, g.contact_width_m
            contact.mu = g.contact_mu
            contact.weight_moments = g.contact_weight_moments
            return [contact]
        contacts = []
        for corner in SOLE_CORNER_FRAMES:
            frame = f"{side}_{corner}"
            task = s.add_position_task(frame, self.robot.get_T_world_frame(frame)[:3, 3])
            task.configure(frame, "soft", 0.0)
            contact = s.add_unilateral_point_contact(task)
            contact.mu = g.contact_mu  # no force cost: the QP's torque cost spreads the load over the corners
            contacts.append(contact)
        return contacts

    def set_standing(self, standing: bool) -> None:
        """The horizontal CoM damping of the standing mode (`gains.com_kd_standing`) or of walking (`gains.com_kd`)."""
        self.com_xy_task.kd = self.gains.com_kd_standing if standing else self.gains.com_kd

    def _set_stance(self, side: str, stance: bool) -> None:
        g = self.gains
        task = self.foot_tasks[side]
        if stance:
            task.configure(f"{side}_foot", "hard", 1.0, 1.0)
            task.position().kp, task.position().kd = g.stance_kp, 2.0 * np.sqrt(max(g.stance_kp, 0.0)) + 10.0
            task.orientation().kp, task.orientation().kd = g.stance_kp, 2.0 * np.sqrt(max(g.stance_kp, 0.0)) + 10.0
        else:
            task.configure(f"{side}_foot", "soft", g.swing_weight, g.swing_weight)
            task.position().kp, task.position().kd = g.swing_kp, g.swing_kd
            task.orientation().kp, task.orientation().kd = g.swing_kp, g.swing_kd
        for contact in self.contacts[side]:
            contact.active = stance
        self.stance[side] = stance

    def set_state(self, q_pin: np.ndarray, v_pin: np.ndarray) -> None:
        """Load the measured Pinocchio state (q (36,), v (35,)) into the QP's robot."""
        self.robot.state.q = q_pin
        self.robot.state.qd = v_pin
        self.robot.update_kinematics()

    def update_contacts(self, targets: WalkTargets, foot_force_N: dict[str, float]) -> None:
        """Switch a foot to stance when the plan says support AND it measurably touches the ground."""
        planned = {"left": targets.support_left, "right": targets.support_right}
        for side in SIDES:
            other = "right" if side == "left" else "left"
            touching = foot_force_N[side] > self.gains.contact_force_threshold_N
            if self.stance[side] and not planned[side] and self.stance[other]:
                self._set_stance(side, False)
                self.liftoffs += 1
            elif not self.stance[side] and planned[side] and touching:
                # hold the foot where it touched down (measured, flattened to the ground)
                T = np.array(self.robot.get_T_world_frame(f"{side}_foot"))
                T_flat = np.array(placo.flatten_on_floor(T))
                T_flat[2, 3] = sole_ground_height_m(T)
                self.T_world_stance[side] = T_flat
                self._set_stance(side, True)

    def ground_rise(self) -> float:
        """Slope estimate: rise per metre (tan of the pitch) of the ground along the support
        foot's x axis, from the measured support foot orientation (blind, no height map)."""
        if not self.gains.terrain_adaptation:
            return 0.0
        support = [s for s in SIDES if self.stance[s]]
        if not support:
            return 0.0
        x_axis = np.asarray(self.robot.get_T_world_frame(f"{support[0]}_foot"))[:3, 0].tolist()  # the foot's x axis, world
        rise = x_axis[2] / max(math.hypot(x_axis[0], x_axis[1]), 1e-6)
        dead, limit = self._terrain_rise_deadband_limit
        rise = math.copysign(max(abs(rise) - dead, 0.0), rise)  # np.sign(rise) * ... (0 stays 0)
        return clamp(rise, -limit, limit)

    def posture_weight_for(self, slope_sensed_s: float) -> float:
        """Posture-task weight after a slope has been sensed for `slope_sensed_s` s without a break.

        The posture reference is the flat-ground kinematic walk's: from `gains.slope_posture_after_s`
        on, the weight is `gains.slope_posture_weight` (when set), else `gains.posture_weight`.
        """
        g = self.gains
        # 1e-9 s: the time is a sum of ticks, which may fall short of a multiple of the tick by rounding
        if g.slope_posture_weight is not None and slope_sensed_s > 0.0 and slope_sensed_s + 1e-9 >= g.slope_posture_after_s:
            return g.slope_posture_weight
        return g.posture_weight

    def set_posture_weight(self, weight: float) -> None:
        """Reconfigure the posture task's weight (only when it changes)."""
        if weight != self.posture_weight:
            self.posture_task.configure("posture", "soft", weight)
            self.posture_weight = weight

    def terrain_adapted_swing_target(self, side: str, T_planned: np.ndarray, rise: float) -> np.ndarray:
        """The planned (flat-ground, z = 0) swing foot pose put on the support foot's ground height,
        then lifted and pitched onto the estimated slope `rise` (this tick's `ground_rise()`)."""
        other = "right" if side == "left" else "left"
        T_support = self.T_world_stance[other]
        T = np.array(T_planned, dtype=float)
        if self.gains.terrain_adaptation:
            T[2, 3] += T_support[2, 3]  # the plan lives on z = 0: put it on the support foot's ground
        if rise == 0.0:
            return T
        heading = T_support[:3, 0].copy()
        heading[2] = 0.0
        heading /= max(np.linalg.norm(heading), 1e-9)
        along_m = float(heading @ (T_planned[:3, 3] - T_support[:3, 3]))
        T[2, 3] += rise * along_m
        pitch = -np.arctan(rise)  # rotation about the foot's y axis that raises its toe by atan(rise)
        c, s_ = np.cos(pitch), np.sin(pitch)
        T[:3, :3] = T[:3, :3] @ np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
        return T

    def hand_load_generalized_force(self, wrench_ext_world: dict[str, np.ndarray]) -> np.ndarray:
        """Generalised force (nv,) = (35,) of the known hand loads: -sum_hands J_hand^T w_ext.

        J_hand (6, nv) is the hand frame's Jacobian in the world-aligned frame, w_ext (6,) [force N,
        torque N m] the wrench BY the environment ON the hand (world frame). The QP's equation of
        motion is tau = M qdd + h + this - J_contacts^T f. It is what PlaCo's external wrench
        contact encodes with 6 decision variables per hand pinned to w_ext by hard equalities;
        passed as a known force, those 12 variables and equalities leave the QP (same solution to
        1e-10 N m; the equality elimination was the costliest part of the solve).
        """
        tau = np.zeros(self._nv)
        for side in SIDES:
            w = np.asarray(wrench_ext_world[side], dtype=float)
            if w.any():
                tau -= np.asarray(self.robot.frame_jacobian(f"{side}_hand", "local_world_aligned")).T @ w
        return tau

    def solve(self, targets: WalkTargets, hands: HandTargets) -> np.ndarray:
        """Return joint torques (29,) in joint order. Raises QPFailure."""
        for task in (self.com_xy_task, self.com_z_task):
            task.target_world = targets.com_pos_m
            task.dtarget_world = targets.com_vel_mps
            task.ddtarget_world = targets.com_acc_mps2
        self.trunk_task.R_world_frame = targets.R_world_trunk
        if self.pelvis_yaw_task is not None:
            self.pelvis_yaw_task.R_world_frame = targets.R_world_trunk
        planned_T = {"left": targets.T_world_left, "right": targets.T_world_right}
        planned_v = {"left": targets.v_world_left, "right": targets.v_world_right}
        planned_support = {"left": targets.support_left, "right": targets.support_right}
        rise = self.ground_rise()  # once per tick: the swing target and the posture weight use it
        for side in SIDES:
            task = self.foot_tasks[side]
            if self.stance[side]:
                self._late_s[side] = 0.0
                if self.gains.contact_model == "corners":  # the friction pyramids in the sole's axes, as a planar contact's
                    R_world_sole = np.asarray(self.robot.get_T_world_frame(f"{side}_foot"))[:3, :3]
                    for contact in self.contacts[side]:
                        contact.R_world_surface = R_world_sole
                task.T_world_frame = self.T_world_stance[side]
                task.position().dtarget_world = _ZERO3  # PlaCo copies it
            else:
                T = self.terrain_adapted_swing_target(side, planned_T[side], rise)
                if planned_support[side]:
                    # the plan says this foot should carry weight but it has not touched: lower it slowly
                    self._late_s[side] += self.dt_s
                    T = T.copy()
                    T[2, 3] -= min(self.gains.late_foot_lowering_mps * self._late_s[side], self.gains.late_foot_max_m)
                task.T_world_frame = T
                task.position().dtarget_world = planned_v[side]
        for side in SIDES:
            self.hand_tasks[side].T_a_b = hands.T_trunk_hand[side]
        extra = self.hand_load_generalized_force(hands.wrench_ext_world)
        if hands.force_body_world_N is not None and np.asarray(hands.force_body_world_N).any():
            J = np.asarray(self.robot.frame_jacobian(hands.force_body_frame, "local_world_aligned"))[:3]
            extra = extra - J.T @ np.asarray(hands.force_body_world_N, dtype=float)
        self.solver.extra_force = extra
        self.slope_sensed_s = self.slope_sensed_s + self.dt_s if rise != 0.0 else 0.0
        self.set_posture_weight(self.posture_weight_for(self.slope_sensed_s))
        self.posture_task.set_joints(targets.q_posture)
        return self._solve_degrading(targets)

    def _solve_degrading(self, targets: WalkTargets) -> np.ndarray:
        """Solve at the first of `SOLVE_LEVELS` that gives finite torques (29,); QPFailure if none.

        A hard stance task asks the foot to stop dead; when the foot is rotating on an edge or
        slipping, that demand and the torque limits may have no joint solution: the softer levels
        keep the robot controlled instead of ending the episode.
        """
        tau = self._qp_torques()
        level = "nominal"
        if tau is None:
            level = "soft_stance"
            stance = [side for side in SIDES if self.stance[side]]
            w = self.gains.fallback_stance_weight
            for side in stance:
                self.foot_tasks[side].configure(f"{side}_foot", "soft", w, w)
            try:
                tau = self._qp_torques()
                if tau is None:
                    level = "no_torque_limits"
                    self.solver.enable_torque_limits(False)
                    try:
                        tau = self._qp_torques()
                    finally:
                        self.solver.enable_torque_limits(True)
                    if tau is not None:
                        tau = np.clip(tau, -self.effort_limits_Nm, self.effort_limits_Nm)
            finally:
                for side in stance:
                    self._set_stance(side, True)
        if tau is None:
            level = "joint_pd"
            tau = self.joint_pd_torques(targets.q_posture_rad)
            self.last_qdd = np.zeros(self._nv)
        if not np.isfinite(tau).all():
            raise QPFailure("no finite torques (QP, its fallbacks and the joint PD)")
        self.level_counts[level] += 1
        self.last_level = level
        return tau

    def predicted_com_acc_mps2(self) -> np.ndarray | None:
        """CoM acceleration (3,) m/s^2 of this tick's solution, J_com qdd + dJ_com v; None after
        the joint-PD fallback (no prediction)."""
        if self.last_level == "joint_pd":
            return None
        # Pinocchio's second-order forward kinematics on the robot's model (= J_com qdd + dJ_com v to
        # ~1e-15; PlaCo's com_jacobian_time_variation costs ~4x the instructions)
        state = self.robot.state
        pin.centerOfMass(self._pin_model, self._pin_data, state.q, state.qd, self.last_qdd)
        return np.array(self._pin_data.acom[0])

    def _qp_torques(self) -> np.ndarray | None:
        """One PlaCo solve: joint torques (29,), or None without a finite solution."""
        result = self.solver.solve(False)  # the next tick loads the measured state anyway
        if not result.success:
            return None
        tau = np.asarray(result.tau, dtype=float)[6:]
        if not np.isfinite(tau).all():
            return None
        self.last_qdd = np.asarray(result.qdd, dtype=float)
        return tau

    def joint_pd_torques(self, q_posture_rad: np.ndarray) -> np.ndarray:
        """Joint PD to the posture reference (29,) N m, gains gains.posture_kp / posture_kd, clipped
        to the effort limits: the last level, which needs no QP."""
        q = np.asarray(self.robot.state.q, dtype=float)[7:]
        qd = np.asarray(self.robot.state.qd, dtype=float)[6:]
        g = self.gains
        tau = g.fallback_pd_kp_per_effort * self.effort_limits_Nm * (np.asarray(q_posture_rad) - q) \
            - g.fallback_pd_kd_per_effort_s * self.effort_limits_Nm * qd
        return np.clip(tau, -self.effort_limits_Nm, self.effort_limits_Nm)
