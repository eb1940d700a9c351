"""QP whole-body controller: properties of the torque QP and of the residual channel."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from hybrid_cola.controllers.wbc.config import QPGains, WBCConfig
from hybrid_cola.controllers.wbc.controller import MeasuredState, QPWholeBodyController, residual_stiffness
from hybrid_cola.controllers.wbc.dynamics_qp import SOLE_CORNERS_FOOT_M, DynamicsQP, HandTargets
from hybrid_cola.robots.g1 import BASE_LINK, SOLE_CORNER_FRAMES, load_g1
from hybrid_cola.robots.models import mj_qpos_to_pin, mj_qvel_to_pin
from hybrid_cola.sim import scene as scene_mod
from hybrid_cola.sim.episode import EpisodeConfig, run_episode
from hybrid_cola.types import RobotCommand


@pytest.fixture(scope="module")
def wbc() -> QPWholeBodyController:
    return QPWholeBodyController(WBCConfig())


def _standing_state(wbc: QPWholeBodyController) -> MeasuredState:
    q = wbc.q_init_pin.copy()
    return MeasuredState(q_pin=q, v_pin=np.zeros(35), foot_force_N={"left": 160.0, "right": 160.0})


def _static_targets(wbc: QPWholeBodyController):
    """Walk targets that the standing initial pose fulfils exactly (both feet in support)."""
    r = wbc.walk.robot
    from hybrid_cola.controllers.wbc.walk_reference import WalkTargets

    return WalkTargets(
        t_s=0.0, com_pos_m=np.array(r.com_world()), com_vel_mps=np.zeros(3), com_acc_mps2=np.zeros(3),
        T_world_left=np.array(r.get_T_world_left()), T_world_right=np.array(r.get_T_world_right()),
        v_world_left=np.zeros(3), v_world_right=np.zeros(3),
        R_world_trunk=np.array(r.get_T_world_frame("trunk"))[:3, :3], support_left=True, support_right=True,
        q_posture={n: float(r.get_joint(n)) for n in wbc.joint_names},
        q_posture_rad=np.array([float(r.get_joint(n)) for n in wbc.joint_names]),
    )


def _solve_static(wbc: QPWholeBodyController, q_pin: np.ndarray, v_pin: np.ndarray):
    qp = wbc.qp
    qp.set_state(q_pin, v_pin)
    for side in ("left", "right"):
        qp.T_world_stance[side] = np.array(qp.robot.get_T_world_frame(f"{side}_foot"))
        qp._set_stance(side, True)
    hands = HandTargets(T_trunk_hand=wbc.hand_targets_trunk(), wrench_ext_world={s: np.zeros(6) for s in ("left", "right")})
    tau = qp.solve(_static_targets(wbc), hands)
    return tau, qp.last_qdd


def test_fulfilled_tasks_give_zero_acceleration(wbc):
    """At the standing pose with every target met and zero velocity, the QP asks for no motion."""
    tau, qdd = _solve_static(wbc, wbc.q_init_pin.copy(), np.zeros(35))
    assert np.max(np.abs(qdd)) < 5e-3  # rad/s^2 (only the 1e-5 torque cost trades against the tasks)
    # and the torques hold the robot up: gravity compensation is not zero
    assert np.max(np.abs(tau)) > 1.0


def test_hand_load_as_generalized_force_matches_placo_wrench_contact(wbc):
    """A known hand load passed as -J^T w gives the torques of PlaCo's external wrench contact
    (6 decision variables per hand pinned to w by hard equalities), which the QP used before."""
    qp = wbc.qp
    rng = np.random.default_rng(1)
    q = wbc.q_init_pin.copy()
    q[7:] += rng.uniform(-0.05, 0.05, 29)
    v = np.zeros(35)
    v[6:] = rng.uniform(-0.3, 0.3, 29)
    wrench = {"left": np.array([4.0, -2.0, -20.0, 0.3, 0.1, -0.2]), "right": np.array([6.0, 1.0, -15.0, -0.1, 0.2, 0.0])}
    qp.set_state(q, v)
    for side in ("left", "right"):
        qp.T_world_stance[side] = np.array(qp.robot.get_T_world_frame(f"{side}_foot"))
        qp._set_stance(side, True)
    tau = qp.solve(_static_targets(wbc), HandTargets(T_trunk_hand=wbc.hand_targets_trunk(), wrench_ext_world=wrench))
    # the same tick with PlaCo's contacts instead of the generalised force
    s = qp.solver
    contacts = []
    for side in ("left", "right"):
        c = s.add_external_wrench_contact(f"{side}_hand", "world")
        c.w_ext = wrench[side]
        contacts.append(c)
    s.extra_force = np.zeros(35)
    try:
        tau_ref = np.asarray(s.solve(False).tau)[6:]
    finally:
        for c in contacts:
            s.remove_contact(c)
    assert np.max(np.abs(tau - tau_ref)) < 1e-6  # N m (same QP solution, different elimination)
    # the load changes the torques (the test is not vacuous) ...
    no_load = qp.hand_load_generalized_force({s_: np.zeros(6) for s_ in ("left", "right")})
    assert not no_load.any()
    # ... and its base rows are the load's net force in the pelvis frame, with the sign of -J^T w
    gen = qp.hand_load_generalized_force(wrench)
    R_world_pelvis = np.array(qp.robot.get_T_world_fbase())[:3, :3]
    np.testing.assert_allclose(gen[:3], -R_world_pelvis.T @ (wrench["left"][:3] + wrench["right"][:3]), atol=1e-9)


def test_torques_respect_limits_from_perturbed_states(wbc):
    rng = np.random.default_rng(0)
    effort = load_g1().effort_limits_Nm
    for _ in range(5):
        q = wbc.q_init_pin.copy()
        q[7:] += rng.uniform(-0.15, 0.15, 29)
        v = np.zeros(35)
        v[6:] = rng.uniform(-1.0, 1.0, 29)
        tau, _ = _solve_static(wbc, q, v)
        assert np.all(np.abs(tau) <= effort + 1e-6)


def _yawing_single_support(contact_model: str) -> tuple[DynamicsQP, np.ndarray]:
    """Left foot in stance, right in swing, the trunk target yawed 0.5 rad with a stiff trunk
    task: a tick that asks the stance foot for a large yaw moment. Returns the QP after the solve
    and the stance foot's pose (4, 4)."""
    cfg = WBCConfig()
    cfg = replace(cfg, gains=replace(cfg.gains, contact_model=contact_model, trunk_kp=400.0, trunk_weight=10.0))
    wbc = QPWholeBodyController(cfg)
    qp = wbc.qp
    qp.set_state(wbc.q_init_pin.copy(), np.zeros(35))
    qp.T_world_stance["left"] = np.array(qp.robot.get_T_world_frame("left_foot"))
    qp._set_stance("left", True)
    qp._set_stance("right", False)
    c, s = np.cos(0.5), np.sin(0.5)
    targets = _static_targets(wbc)
    targets.R_world_trunk = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ targets.R_world_trunk
    targets.support_right = False
    qp.solve(targets, HandTargets(T_trunk_hand=wbc.hand_targets_trunk(), wrench_ext_world={k: np.zeros(6) for k in ("left", "right")}))
    assert qp.last_level == "nominal"
    return qp, np.array(qp.robot.get_T_world_frame("left_foot"))


def test_corner_contacts_keep_the_yaw_moment_within_friction():
    """With a point contact at each sole corner (the simulated foot's contact spheres), every
    corner force is unilateral and inside its friction pyramid, so the stance foot's yaw moment
    stays within what friction at the corners can give: sum_i |r_i| sqrt(2) mu f_z,i. PlaCo's
    planar contact bounds the ZMP but not the yaw moment: the same tick asks it for more than
    that bound, and a simulated foot then spins on the ground."""
    mu = QPGains().contact_mu
    qp, T_foot = _yawing_single_support("corners")
    yaw_Nm, bound_Nm = 0.0, 0.0
    for corner, contact in zip(SOLE_CORNER_FRAMES, qp.contacts["left"]):
        f = np.asarray(contact.wrench, dtype=float)  # (3,) N, world axes (the sole is flat here)
        assert f[2] >= -1e-6
        assert abs(f[0]) <= mu * f[2] + 1e-6 and abs(f[1]) <= mu * f[2] + 1e-6
        r = np.asarray(qp.robot.get_T_world_frame(f"left_{corner}"))[:3, 3] - T_foot[:3, 3]
        yaw_Nm += float(np.cross(r, f)[2])
        bound_Nm += float(np.linalg.norm(r[:2])) * np.sqrt(2.0) * mu * max(f[2], 0.0)
    assert 10.0 < abs(yaw_Nm) <= bound_Nm + 1e-6  # the tick does ask for a yaw moment
    assert all(not c.active for c in qp.contacts["right"])  # the swing foot carries nothing

    planar, _ = _yawing_single_support("planar")
    (contact,) = planar.contacts["left"]
    w = np.asarray(contact.wrench, dtype=float)  # (6,) foot frame: force, moment
    corner_lever_max_m = float(np.max(np.hypot(SOLE_CORNERS_FOOT_M[:, 0], SOLE_CORNERS_FOOT_M[:, 1])))
    assert abs(w[5]) > corner_lever_max_m * np.sqrt(2.0) * mu * w[2]


def test_com_damping_is_lower_horizontally_while_walking(wbc):
    """The CoM is two tasks: horizontal (2 rows, kd com_kd walking, com_kd_standing standing) and
    vertical (1 row, kd com_z_kd)."""
    g, qp = wbc.cfg.gains, wbc.qp
    _solve_static(wbc, wbc.q_init_pin.copy(), np.zeros(35))  # the tasks' A matrices are filled at a solve
    horizontal, vertical = qp.com_xy_task, qp.com_z_task
    assert np.atleast_2d(horizontal.A).shape == (2, 35) and np.atleast_2d(vertical.A).shape == (1, 35)
    qp.set_standing(False)
    assert (horizontal.kd, vertical.kd) == (g.com_kd, g.com_z_kd) == (12.0, 20.0)
    qp.set_standing(True)
    assert horizontal.kd == g.com_kd_standing == 20.0


def test_zero_residual_changes_nothing_and_residual_is_additive():
    """Two identical controllers, identical states: residual 0 == no residual; dq adds K dq."""
    cmd = RobotCommand(0.0, 0.0, 0.0, 0.72)
    a, b = QPWholeBodyController(), QPWholeBodyController()
    tau_none = a.step(_standing_state(a), cmd)
    tau_zero = b.step(_standing_state(b), cmd, dq_residual_rad=np.zeros(29))
    # two controller instances agree to solver round-off only
    np.testing.assert_allclose(tau_none, tau_zero, rtol=0, atol=1e-8)
    c = QPWholeBodyController()
    dq = np.zeros(29)
    dq[3] = 0.01  # left knee
    tau_res = c.step(_standing_state(c), cmd, dq_residual_rad=dq)
    K = residual_stiffness()
    np.testing.assert_allclose(tau_res - tau_none, K * dq, atol=1e-8)
    assert K[3] == pytest.approx(2.0 * 139.0)


def test_static_lean_balances_hand_moment(wbc):
    """A 20 N pull forward at 0.6 m height on a 33.34 kg robot: c_x = -(0.6 * 20) / (m g)."""
    m = wbc.total_mass_kg
    hands = {s: np.eye(4) for s in ("left", "right")}
    for s in hands:
        hands[s][:3, 3] = [0.3, 0.0, 0.6]
    wrench = {"left": np.array([10.0, 0, 0, 0, 0, 0]), "right": np.array([10.0, 0, 0, 0, 0, 0])}
    lean = wbc.static_lean_m(np.array([0.3, 0.0, 0.6]), 0.0, hands, wrench)
    assert lean[0] == pytest.approx(-0.6 * 20.0 / (m * 9.81))
    assert lean[1] == pytest.approx(0.0)
    # a downward load in front of the CoM shifts the CoM back: -0.1 m * 50 N / (m g)
    wrench = {s: np.array([0, 0, -25.0, 0, 0, 0]) for s in hands}
    lean = wbc.static_lean_m(np.array([0.2, 0.0, 0.6]), 0.0, hands, wrench)
    assert lean[0] == pytest.approx(0.1 * -50.0 / (m * 9.81))


def test_command_is_clamped(wbc):
    c = wbc.clamp_command(RobotCommand(5.0, -5.0, 9.0, 0.1))
    cfg = wbc.cfg
    # walking: the height's limits are the walking ones
    assert c.tolist() == [cfg.max_vx_mps, -cfg.max_vy_mps, cfg.max_wz_radps, cfg.min_walking_root_height_m]
    assert wbc.clamp_command(RobotCommand(0.3, 0.0, 0.0, 2.0))[3] == cfg.max_walking_root_height_m
    # standing (zero velocity): the full range
    assert wbc.clamp_command(RobotCommand(0.0, 0.0, 0.0, 0.1))[3] == cfg.root_height_range_m[0]
    assert wbc.clamp_command(RobotCommand(0.0, 0.0, 0.0, 2.0))[3] == cfg.root_height_range_m[1]


def test_applied_command_is_the_clamped_rate_limited_command_of_the_last_tick():
    wbc = QPWholeBodyController(WBCConfig())
    h0 = wbc.applied_command[3]
    wbc.step(_standing_state(wbc), RobotCommand(5.0, 0.0, 0.0, 0.5))
    cfg = wbc.cfg
    dh_max = cfg.root_height_rate_mps * cfg.control_dt_s  # 0.15 m/s x 10 ms = 1.5 mm per tick
    np.testing.assert_allclose(wbc.applied_command, [cfg.max_vx_mps, 0.0, 0.0, h0 - dh_max], atol=1e-12)
    wbc.applied_command[0] = 99.0  # a copy: the controller's command is untouched
    assert wbc.applied_command[0] == cfg.max_vx_mps


def test_stance_feet_do_not_move_while_standing():
    """Closed loop in MuJoCo with the QP holding both feet as stance (no stepping) for 1 s."""
    wbc = QPWholeBodyController()
    scene = scene_mod.build_scene(scene_mod.SceneConfig(object_name=None), wbc.initial_joint_positions_rad())
    m, d = scene.model, scene.data
    foot0 = np.array([d.site_xpos[i].copy() for i in scene.foot_site_ids])
    targets = _static_targets(wbc)
    # the plan's world is shifted from the scene's: move the static targets onto the real feet
    shift = foot0.mean(axis=0) - 0.5 * (targets.T_world_left[:3, 3] + targets.T_world_right[:3, 3])
    shift[2] = 0.0
    targets.com_pos_m = targets.com_pos_m + shift
    qp = wbc.qp
    dec = int(round(wbc.cfg.control_dt_s / m.opt.timestep))
    first = True
    for k in range(int(1.0 / m.opt.timestep)):
        if k % dec == 0:
            qp.set_state(mj_qpos_to_pin(d.qpos[:36]), mj_qvel_to_pin(d.qpos[:36], d.qvel[:35]))
            if first:
                for side in ("left", "right"):
                    qp.T_world_stance[side] = np.array(qp.robot.get_T_world_frame(f"{side}_foot"))
                    qp._set_stance(side, True)
                first = False
            hands = HandTargets(T_trunk_hand=wbc.hand_targets_trunk(), wrench_ext_world={s: np.zeros(6) for s in ("left", "right")})
            d.ctrl[:29] = qp.solve(targets, hands)
        mujoco.mj_step(m, d)
    mujoco.mj_kinematics(m, d)
    foot1 = np.array([d.site_xpos[i] for i in scene.foot_site_ids])
    assert np.max(np.linalg.norm(foot1 - foot0, axis=1)) < 2e-3
    assert d.qpos[2] > 0.65  # still standing


def test_torque_between_ticks_is_velocity_feedback_around_the_planned_motion():
    """tau_tick + Kd (v_tick + qdd dt - v), Kd = scale x effort limit; scale 0 holds the tick's torques."""
    wbc = QPWholeBodyController(replace(WBCConfig(), inter_tick_kd_per_effort_s=0.03))
    wbc.last_targets = _static_targets(wbc)  # as after a tick
    wbc.last_tau_Nm = np.linspace(-5.0, 5.0, 29)
    wbc._tick_joint_vel_radps = np.full(29, 0.2)
    wbc._tick_joint_acc_radps2 = np.full(29, 10.0)
    v = np.full(29, 0.1)
    tau = wbc.torque_between_ticks(v, 0.005)  # planned 0.2 + 10 x 0.005 = 0.25 rad/s, measured 0.1
    np.testing.assert_allclose(tau, wbc.last_tau_Nm + 0.03 * wbc.desc.effort_limits_Nm * 0.15, rtol=1e-12)
    assert tau[3] > wbc.last_tau_Nm[3]  # slower than planned: pushes forward
    held = QPWholeBodyController(replace(WBCConfig(), inter_tick_kd_per_effort_s=0.0))
    held.last_targets, held.last_tau_Nm = wbc.last_targets, wbc.last_tau_Nm
    assert held.torque_between_ticks(v, 0.005) is held.last_tau_Nm


def test_inter_tick_gain_is_validated():
    with pytest.raises(ValueError, match="inter_tick_kd_per_effort_s"):
        WBCConfig(inter_tick_kd_per_effort_s=-0.1)


def test_slope_posture_weight_needs_a_sustained_slope(wbc):
    """The posture weight drops to `slope_posture_weight` only after a slope has been sensed for
    `slope_posture_after_s` without a break (flat-ground foot-pitch transients last <= 70 ms)."""
    qp = wbc.qp
    g = qp.gains
    assert g.posture_weight == 1e-2 and g.slope_posture_weight == 1e-3 and g.slope_posture_after_s == 0.25
    assert qp.posture_weight_for(0.0) == g.posture_weight
    assert qp.posture_weight_for(0.24) == g.posture_weight
    assert qp.posture_weight_for(0.25) == g.slope_posture_weight
    off = SimpleNamespace(gains=replace(g, slope_posture_weight=None))
    assert DynamicsQP.posture_weight_for(off, 5.0) == g.posture_weight


def test_solve_switches_the_posture_weight_after_a_sustained_slope(wbc, monkeypatch):
    """Through `solve`: 0.25 s (25 ticks) of a sensed slope switch the weight; one flat tick resets it."""
    qp = wbc.qp
    q = wbc.q_init_pin.copy()
    rise = {"value": 0.1}
    monkeypatch.setattr(qp, "ground_rise", lambda: rise["value"])
    qp.slope_sensed_s = 0.0
    qp.set_posture_weight(qp.gains.posture_weight)
    weights = []
    for _ in range(26):
        _solve_static(wbc, q, np.zeros(35))
        weights.append(qp.posture_weight)
    n_ticks = round(qp.gains.slope_posture_after_s / qp.dt_s)
    assert weights[:n_ticks - 1] == [qp.gains.posture_weight] * (n_ticks - 1)
    assert weights[n_ticks - 1:] == [qp.gains.slope_posture_weight] * (27 - n_ticks)
    rise["value"] = 0.0
    _solve_static(wbc, q, np.zeros(35))
    assert qp.slope_sensed_s == 0.0 and qp.posture_weight == qp.gains.posture_weight


def test_slope_posture_gains_are_validated():
    with pytest.raises(ValueError, match="slope_posture_weight"):
        WBCConfig(gains=QPGains(slope_posture_weight=-1.0))
    with pytest.raises(ValueError, match="slope_posture_after_s"):
        WBCConfig(gains=QPGains(slope_posture_after_s=float("nan")))


def test_the_initial_pose_does_not_depend_on_the_c_rand_draws():
    """PlaCo's reach_initial_pose draws from libc rand(); the snapped pose is the same for any seed
    (a Ray or torch thread drawing from rand() cannot change an episode)."""
    import ctypes

    from hybrid_cola.controllers.wbc.walk_reference import INITIAL_POSE_GRID, snapped_configuration

    libc = ctypes.CDLL(None)
    poses = []
    for seed in (1, 2, 987654):
        libc.srand(seed)
        poses.append(QPWholeBodyController().q_init_pin)
    assert all(np.array_equal(poses[0], q) for q in poses[1:])
    q = np.concatenate([[0.1 + 3e-12, -0.2, 0.7], [0.0, 0.0, 0.6, 0.8 + 2e-11], np.full(29, 0.3 - 4e-11)])
    snapped = snapped_configuration(q)
    assert snapped[0] == pytest.approx(0.1, abs=1e-15) and np.linalg.norm(snapped[3:7]) == pytest.approx(1.0, abs=1e-15)
    assert np.abs(snapped[7:] - 0.3).max() < INITIAL_POSE_GRID


def test_pelvis_yaw_task_is_the_world_z_row_of_the_pelvis_angular_jacobian(wbc):
    """One QP row: the pelvis's world-frame angular Jacobian's z row (its yaw), nothing else."""
    qp = wbc.qp
    assert wbc.cfg.gains.pelvis_yaw_weight > 0.0 and qp.pelvis_yaw_task is not None
    _solve_static(wbc, wbc.q_init_pin.copy(), np.zeros(35))
    A = np.atleast_2d(qp.pelvis_yaw_task.A)
    J_world = np.asarray(qp.robot.frame_jacobian(BASE_LINK, "world"))  # (6, 35): linear, angular
    assert A.shape == (1, 35)
    np.testing.assert_allclose(A[0], J_world[5], atol=1e-12)
    assert QPWholeBodyController(WBCConfig(gains=QPGains(pelvis_yaw_weight=0.0))).qp.pelvis_yaw_task is None


def test_pelvis_yaw_task_removes_the_pelvis_yaw_sway_of_the_gait():
    """Walking, the legs turn the pelvis about the held torso at every step; the pelvis yaw task
    holds it to the planned heading. 5 s of carrying the box straight behind the partner (the
    reference yaw rate is zero): the pelvis yaw-rate error with and without the task (measured
    0.037 and 0.151 rad/s)."""

    def yaw_error_radps(weight: float) -> float:
        r = run_episode(EpisodeConfig(controller="wbc", scenario="straight", object="box", seed=0, duration_s=5.0,
                                      suite="carry", wbc=WBCConfig(gains=QPGains(pelvis_yaw_weight=weight))))
        assert not r.fell and r.metrics["steps"] >= 4
        return float(r.metrics["yaw_rate_err_inst_radps"])

    assert yaw_error_radps(1.0) < 0.5 * yaw_error_radps(0.0)
