"""The QP whole-body controller: command [vx, vy, wz, root height] + hand targets -> joint torques.

Per control tick (100 Hz by default, `WBCConfig.control_dt_s`; between ticks
`torque_between_ticks` at the physics rate):
1. rate-limit the command; advance the kinematic walk reference (footsteps, CoM, posture);
2. load the measured state into the torque QP, switch foot contacts from plan + measured force;
3. hands: targets in the robot's heading frame, the measured hand wrench as a known external load,
   and a static CoM lean that balances the moment of that load;
4. solve; add the learned residual as `tau += K_residual * dq_residual` (zero residual: unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from hybrid_cola.controllers.wbc.config import WBCConfig
from hybrid_cola.controllers.wbc.dcm_feedback import com_acceleration_xy, zmp_command_xy
from hybrid_cola.controllers.wbc.disturbance_observer import DisturbanceObserver
from hybrid_cola.controllers.wbc.dynamics_qp import SIDES, DynamicsQP, HandTargets, QPFailure
from hybrid_cola.controllers.wbc.hand_load import split_hand_load
from hybrid_cola.controllers.wbc.support_polygon import capture_point_xy, convex_hull_xy, foot_corners_xy, lipm_omega_per_s
from hybrid_cola.controllers.wbc.walk_reference import LEFT, WalkReference, WalkTargets
from hybrid_cola.mathutil import clamp
from hybrid_cola.robots import g1 as g1_mod
from hybrid_cola.robots.models import placo_robot
from hybrid_cola.types import GRAVITY_MPS2, RobotCommand

__all__ = ["MeasuredState", "QPWholeBodyController", "QPFailure", "residual_stiffness"]


@dataclass
class MeasuredState:
    """What the WBC reads each tick (Pinocchio conventions, world frame).

    q_pin (36,): base position, base quaternion (x, y, z, w), 29 joint angles (rad).
    v_pin (35,): base linear + angular velocity in the base frame, 29 joint velocities (rad/s).
    foot_force_N: side -> measured normal contact force of that foot.
    hand_wrench_world: side -> (6,) external wrench on the hand (force N, torque N m), world frame.
    """

    q_pin: np.ndarray
    v_pin: np.ndarray
    foot_force_N: dict[str, float]
    hand_wrench_world: dict[str, np.ndarray] = field(default_factory=lambda: {s: np.zeros(6) for s in SIDES})


def residual_stiffness(desc: g1_mod.G1Description | None = None) -> np.ndarray:
    """Default stiffness (N m / rad, shape (29,)) that turns a joint-target correction into torque.

    Proportional to each joint's effort limit (legs stiff, wrists soft): 2 x effort limit per rad.
    """
    desc = desc or g1_mod.load_g1()
    return 2.0 * desc.effort_limits_Nm


class QPWholeBodyController:
    """Step 1 of hybrid-cola: the classical QP WBC that every other controller drives."""

    def __init__(self, cfg: WBCConfig = WBCConfig()):
        self.cfg = cfg
        self.desc = g1_mod.load_g1()
        self.joint_names = self.desc.joint_names
        q_init = self.desc.nominal_joint_pos_rad()
        self.walk = WalkReference(cfg, q_init)
        self.robot = placo_robot(self.desc)
        self.qp = DynamicsQP(self.robot, cfg.gains, cfg.control_dt_s, self.joint_names)
        # scale x effort limit, once: G1Description.effort_limits_Nm builds a new array at every call
        self._inter_tick_kd_Nms = cfg.inter_tick_kd_per_effort_s * self.desc.effort_limits_Nm
        self.K_residual = np.asarray(cfg.residual_kp_Nm_per_rad, dtype=float) if cfg.residual_kp_Nm_per_rad else residual_stiffness(self.desc)
        # initial configuration = the kinematic walk's initial pose (feet on the ground at z = 0)
        self.q_init_pin = np.array(self.walk.robot.state.q, dtype=float)
        self.total_mass_kg = float(self.robot.total_mass())
        T_world_pelvis0 = np.array(self.walk.robot.get_T_world_fbase())
        self.root_height0_m = float(T_world_pelvis0[2, 3])
        T_world_trunk0 = np.array(self.walk.robot.get_T_world_frame("trunk"))
        self.T_trunk_hand0 = {
            s: np.linalg.inv(T_world_trunk0) @ np.array(self.walk.robot.get_T_world_frame(f"{s}_hand")) for s in SIDES
        }
        self.com_minus_root_m = float(self.walk.robot.com_world()[2]) - self.root_height0_m
        self.disturbance = DisturbanceObserver(cfg.disturbance, self.total_mass_kg, cfg.control_dt_s)
        self._init_state()

    # -- public API -------------------------------------------------------------------------------
    def _init_state(self) -> None:
        # Only the command/filter state: the walk plan cannot be rewound, so an episode builds its
        # own controller (a public reset() that left the plan running would be a trap).
        self._cmd = np.array([0.0, 0.0, 0.0, self.root_height0_m])
        self._lean_xy_m = np.zeros(2)
        self._hand_load = {s: np.zeros(6) for s in SIDES}
        self._height_i_m = 0.0
        self.last_targets: WalkTargets | None = None
        self.last_tau_Nm = np.zeros(len(self.joint_names))
        self._anchored = False

    def initial_joint_positions_rad(self) -> np.ndarray:
        """Joint angles (29,) of the initial standing pose, for the scene's reset."""
        return self.q_init_pin[7:].copy()

    @property
    def applied_command(self) -> np.ndarray:
        """The command of the last tick as the walk reference got it: [vx m/s, vy m/s, wz rad/s,
        root height m], shape (4,), clamped and height rate-limited (a copy)."""
        return self._cmd.copy()

    def clamp_command(self, command: RobotCommand) -> np.ndarray:
        """Clamp a command to the WBC's limits: [vx, vy, wz, root height], shape (4,); a non-zero
        velocity (`WalkReference.is_zero_command`) narrows the height's limits to
        `cfg.min_walking_root_height_m`..`cfg.max_walking_root_height_m`."""
        c = self.cfg
        lo, hi = c.root_height_range_m
        v = np.array([clamp(command.vx_mps, c.min_vx_mps, c.max_vx_mps), clamp(command.vy_mps, -c.max_vy_mps, c.max_vy_mps),
                      clamp(command.wz_radps, -c.max_wz_radps, c.max_wz_radps)])
        if not self.walk.is_zero_command(*v):  # crouched, the ankles cannot carry a walk; tall, the knees lock
            lo, hi = max(lo, c.min_walking_root_height_m), min(hi, c.max_walking_root_height_m)
        return np.array([v[0], v[1], v[2], clamp(command.root_height_m, lo, hi)])

    def hand_targets_trunk(self, hand_offset_trunk_m: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Hand pose targets (4, 4) in the trunk frame: the initial grasp pose, optionally shifted."""
        out = {}
        for s in SIDES:
            T = self.T_trunk_hand0[s].copy()
            if hand_offset_trunk_m is not None:
                T[:3, 3] += np.asarray(hand_offset_trunk_m, dtype=float)
            out[s] = T
        return out

    def static_lean_m(self, com_m: np.ndarray, ground_z_m: float, hands_T: dict[str, np.ndarray], wrench: dict[str, np.ndarray],
                      force_body_N: np.ndarray | None = None, force_body_height_m: float = 0.0) -> np.ndarray:
        """CoM shift (2,) that keeps the ZMP in place under the hand forces and a horizontal force
        on the body acting at height `force_body_height_m` above the ground.

        c_xy = [sum_hands((p_xy - c_xy) F_z - (p_z - z_ground) F_xy) - h_body F_body_xy] / (m g)
        (moment balance about the ground).
        """
        lean = np.zeros(2)
        for s in SIDES:
            p = hands_T[s][:3, 3]
            F = wrench[s][:3]
            lean += (p[:2] - com_m[:2]) * F[2] - (p[2] - ground_z_m) * F[:2]
        if force_body_N is not None:
            lean -= force_body_height_m * np.asarray(force_body_N, dtype=float)[:2]
        return lean / (self.total_mass_kg * GRAVITY_MPS2)

    def step(self, state: MeasuredState, command: RobotCommand, hand_offset_trunk_m: np.ndarray | None = None,
             dq_residual_rad: np.ndarray | None = None) -> np.ndarray:
        """One control tick: returns joint torques (29,) in N m (before the simulator's clamp).

        Raises:
            QPFailure: no QP solution (the episode should end as a failure).
        """
        c = self.cfg
        dt = c.control_dt_s
        target = self.clamp_command(command)
        # rate limits: velocity changes go through the step planner anyway; the height is smoothed here
        self._cmd[:3] = target[:3]
        dh = clamp(target[3] - self._cmd[3], -c.root_height_rate_mps * dt, c.root_height_rate_mps * dt)
        self._cmd[3] += dh

        self.qp.set_state(state.q_pin, state.v_pin)
        com_vel_mps = np.asarray(self.robot.com_jacobian(), dtype=float) @ np.asarray(state.v_pin, dtype=float)
        force_body_N = self.disturbance.update(com_vel_mps)
        if not self._anchored:
            # align the plan and the stance feet with where the robot really stands
            for side in SIDES:
                self.qp.T_world_stance[side] = np.array(self.robot.get_T_world_frame(f"{side}_foot"))
            self.walk.re_anchor(LEFT, self.qp.T_world_stance["left"])
            self._anchored = True
        def feet_measured() -> dict[str, np.ndarray]:  # read only at a replan
            return {s: np.array(self.robot.get_T_world_frame(f"{s}_foot")) for s in SIDES}
        beta = dt / (c.hand_load_filter_s + dt)
        for s in SIDES:
            w = np.asarray(state.hand_wrench_world[s], dtype=float)
            self._hand_load[s] = self._hand_load[s] + beta * (w - self._hand_load[s])
        hands_T = self.hand_targets_trunk(hand_offset_trunk_m)
        hands_world = {s: np.array(self.robot.get_T_world_frame(f"{s}_hand")) for s in SIDES}
        if c.hand_load_feedforward:
            load = split_hand_load(self._hand_load, {s: hands_world[s][:3, 3] for s in SIDES}, c.hand_load_split)
        else:
            load = {s: np.zeros(6) for s in SIDES}
        ground_z = 0.5 * (float(self.qp.T_world_stance['left'][2, 3]) + float(self.qp.T_world_stance['right'][2, 3]))
        com_m = np.array(self.robot.com_world())
        if c.hand_load_lean:
            h_body_m = float(self.robot.get_T_world_frame(c.disturbance.frame)[2, 3]) - ground_z
            lean = self.static_lean_m(com_m, ground_z, hands_world, load,
                                      force_body_N if c.disturbance.enabled else None, h_body_m)
            alpha = dt / (c.lean_filter_s + dt)
            self._lean_xy_m += alpha * (lean - self._lean_xy_m)
            n = np.linalg.norm(self._lean_xy_m)
            if n > c.lean_max_m:
                self._lean_xy_m *= c.lean_max_m / n
        # the CoM-to-pelvis offset changes with the posture: close the loop on the measured pelvis height
        self._height_i_m = float(clamp(self._height_i_m + c.root_height_ki_per_s * dt * (self._cmd[3] - (state.q_pin[2] - ground_z)),
                                         -c.root_height_i_max_m, c.root_height_i_max_m))
        ground_offset = ground_z if c.gains.terrain_adaptation else 0.0  # the plan lives on z = 0
        com_dz = self._cmd[3] - self.root_height0_m + self._height_i_m + ground_offset
        self.dcm_world_xy = capture_point_xy(com_m, com_vel_mps, lipm_omega_per_s(max(com_m[2] - ground_z, 0.2)))
        targets = self.walk.advance(dt, self._cmd[0], self._cmd[1], self._cmd[2], com_z_offset_m=com_dz,
                                    com_xy_offset_m=self._lean_xy_m, T_world_feet_measured=feet_measured if c.re_anchor_plan else None,
                                    dcm_world_xy=self.dcm_world_xy - self._lean_xy_m if c.planner_load_compensation
                                    else self.dcm_world_xy,
                                    pendulum_height_m=c.walk.com_height_m + self._cmd[3] - self.root_height0_m)
        self.last_targets = targets
        self.qp.update_contacts(targets, state.foot_force_N)
        if c.dcm.enabled and (self.walk.standing or not c.dcm.standing_only):
            force_xy_N = sum(np.asarray(load[s][:2], dtype=float) for s in SIDES)
            if c.disturbance.enabled:
                force_xy_N = force_xy_N + np.asarray(force_body_N, dtype=float)[:2]
            targets = self.dcm_feedback_targets(targets, com_m, com_vel_mps, ground_z, force_xy_N / self.total_mass_kg)
        self.qp.set_standing(self.walk.standing)
        tau = self.qp.solve(targets, HandTargets(T_trunk_hand=hands_T, wrench_ext_world=load,
                                                 force_body_world_N=force_body_N if c.disturbance.enabled else None,
                                                 force_body_frame=c.disturbance.frame))
        self.disturbance.set_prediction(self.qp.predicted_com_acc_mps2())
        if dq_residual_rad is not None:
            tau = tau + self.K_residual * np.asarray(dq_residual_rad, dtype=float)
        self.last_tau_Nm = tau
        self._tick_joint_vel_radps = np.asarray(state.v_pin[6:], dtype=float).copy()
        self._tick_joint_acc_radps2 = np.asarray(self.qp.last_qdd[6:], dtype=float).copy()
        return tau

    def support_hull_xy(self) -> np.ndarray | None:
        """The stance feet's contact rectangles (QP contact size less `dcm.margin_m`), convex hull
        (K, 2) in the world; None when no foot is in stance."""
        g, margin = self.cfg.gains, self.cfg.dcm.margin_m
        half_l, half_w = max(0.5 * g.contact_length_m - margin, 0.0), max(0.5 * g.contact_width_m - margin, 0.0)
        corners = [foot_corners_xy(self.qp.T_world_stance[s], half_l, half_w) for s in SIDES if self.qp.stance[s]]
        return convex_hull_xy(np.vstack(corners)) if corners else None

    def dcm_feedback_targets(self, targets: WalkTargets, com_m: np.ndarray, com_vel_mps: np.ndarray,
                             ground_z_m: float, force_ext_per_mass_mps2: np.ndarray | None = None) -> WalkTargets:
        """`targets` with the CoM task's reference replaced by the capture-point feedback
        (`dcm_feedback.py`): the measured CoM (3,) m and velocity (3,) m/s as the position and
        velocity targets (no PD error), and as acceleration omega^2 (c - zmp_cmd) + F / m in x, y
        (F: the hand loads and the body-force estimate, horizontal) and the PD on the plan's CoM
        height in z. Unchanged when no foot is in stance."""
        hull = self.support_hull_xy()
        if hull is None or len(hull) < 3:
            return targets
        g = self.cfg.gains
        omega = lipm_omega_per_s(max(float(com_m[2]) - ground_z_m, 0.2))
        zmp = zmp_command_xy(com_m, com_vel_mps, targets.com_pos_m, targets.com_vel_mps, targets.com_acc_mps2,
                             omega, self.cfg.dcm.gain, hull, force_ext_per_mass_mps2)
        self.zmp_command_xy = zmp
        acc = np.empty(3)
        acc[:2] = com_acceleration_xy(com_m, zmp, omega, force_ext_per_mass_mps2)
        acc[2] = (g.com_kp * (targets.com_pos_m[2] - com_m[2]) + g.com_kd * (targets.com_vel_mps[2] - com_vel_mps[2])
                  + targets.com_acc_mps2[2])
        return replace(targets, com_pos_m=np.array(com_m, dtype=float), com_vel_mps=np.array(com_vel_mps, dtype=float),
                       com_acc_mps2=acc)

    def torque_between_ticks(self, joint_vel_radps: np.ndarray, dt_since_tick_s: float) -> np.ndarray:
        """Joint torques (29,) N m for a physics step `dt_since_tick_s` after the last tick.

        tau_tick + Kd (v_tick + qdd_tick dt - v): velocity feedback around the motion the QP
        planned for this tick, with Kd = `cfg.inter_tick_kd_per_effort_s` x effort limit
        (N m s/rad); with the gain 0 the tick's torques are held. joint_vel_radps (29,).
        """
        scale = self.cfg.inter_tick_kd_per_effort_s
        if scale == 0.0 or self.last_targets is None:
            return self.last_tau_Nm
        v_planned = self._tick_joint_vel_radps + self._tick_joint_acc_radps2 * float(dt_since_tick_s)
        return self.last_tau_Nm + self._inter_tick_kd_Nms * (v_planned - np.asarray(joint_vel_radps, dtype=float))

    def joint_targets_rad(self) -> np.ndarray:
        """The WBC's joint-target view (29,): the kinematic posture reference the QP tracks."""
        if self.last_targets is None:
            return self.initial_joint_positions_rad()
        return self.last_targets.q_posture_rad.copy()
