"""The proprioceptive hand-wrench estimator: conventions, the least-squares solve, and recovery of a
known wrench applied in MuJoCo (no wrist F/T involved)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybrid_cola.controllers.base import Proprioception
from hybrid_cola.controllers.force_estimation import (
    ForceEstimatorConfig,
    HandWrenchEstimator,
    hand_wrenches_from_joint_torque,
    pin_state_from_proprio,
    solve_hand_and_torso_wrenches,
    solve_hand_wrenches,
    wrench_penalty_matrix,
)
from hybrid_cola.robots import g1
from hybrid_cola.robots.g1 import SIDES
from hybrid_cola.robots.models import quat_wxyz_to_matrix
from hybrid_cola.sim.scene import SceneConfig, build_scene


def _proprio(t_s=0.0, quat=(1.0, 0.0, 0.0, 0.0), v_world=(0.0, 0.0, 0.0), gyro=(0.0, 0.0, 0.0)) -> Proprioception:
    z = np.zeros(29)
    return Proprioception(t_s, z.copy(), z.copy(), np.array(quat, float), np.array(gyro, float), np.array([0, 0, -1.0]),
                          z.copy(), z.copy(), z.copy(), np.array([0.1, 0.2, 0.7]), np.array(v_world, float))


def test_pin_state_from_proprio_conventions():
    # yaw +90 deg: world +x velocity is -y in the pelvis frame; quaternion reordered to (x, y, z, w)
    c = np.sqrt(0.5)
    q, v = pin_state_from_proprio(_proprio(quat=(c, 0.0, 0.0, c), v_world=(1.0, 0.0, 0.0), gyro=(0.1, 0.2, 0.3)))
    assert q.shape == (36,) and v.shape == (35,)
    np.testing.assert_allclose(q[:7], [0.1, 0.2, 0.7, 0.0, 0.0, c, c])
    np.testing.assert_allclose(v[:6], [0.0, -1.0, 0.0, 0.1, 0.2, 0.3], atol=1e-12)


def test_least_squares_recovers_a_wrench_and_keeps_arms_independent():
    rng = np.random.default_rng(0)
    # 17 load joints (waist 3 + arms 7 + 7); each hand sees the waist and its own arm only
    J = {s: np.zeros((6, 17)) for s in SIDES}
    J["left"][:, :10] = rng.normal(size=(6, 10))
    J["right"][:, [0, 1, 2] + list(range(10, 17))] = rng.normal(size=(6, 10))
    w_true = {"left": np.array([20.0, 0.0, -10.0, 0.5, -0.2, 0.1]), "right": np.array([-5.0, 10.0, -10.0, 0.0, 0.3, 0.0])}
    tau = J["left"].T @ w_true["left"] + J["right"].T @ w_true["right"]
    w = hand_wrenches_from_joint_torque(J, tau, force_reg=1e-9, torque_reg=1e-9)
    for s in SIDES:
        np.testing.assert_allclose(w[s], w_true[s], atol=1e-5)
    # force only: torque rows are zero; a torque-free load is still recovered
    tau_f = J["left"][:3].T @ w_true["left"][:3] + J["right"][:3].T @ w_true["right"][:3]
    w_f = hand_wrenches_from_joint_torque(J, tau_f, 1e-9, 1e-9, estimate_torque=False)
    np.testing.assert_allclose(w_f["left"], np.r_[w_true["left"][:3], 0, 0, 0], atol=1e-5)
    # a huge symmetry weight forces equal hand forces (the least-squares fit of a common force)
    w_s = hand_wrenches_from_joint_torque(J, tau_f, 1e-9, 1e-9, symmetry_reg=1e9, estimate_torque=False)
    np.testing.assert_allclose(w_s["left"][:3], w_s["right"][:3], atol=1e-4)


def test_least_squares_separates_a_torso_force_from_the_hand_wrenches():
    rng = np.random.default_rng(1)
    J = {s: np.zeros((6, 17)) for s in SIDES}
    J["left"][:, :10] = rng.normal(size=(6, 10))
    J["right"][:, [0, 1, 2] + list(range(10, 17))] = rng.normal(size=(6, 10))
    J_torso_xy = np.zeros((2, 17))
    J_torso_xy[:, :3] = rng.normal(size=(2, 3))  # a torso force loads the waist only
    penalty = wrench_penalty_matrix(1e-9, 1e-9, 0.0, 6)
    w_hand = {"left": np.array([3.0, -2.0, -10.0, 0.1, 0.0, 0.2]), "right": np.array([1.0, 4.0, -8.0, 0.0, -0.1, 0.0])}
    f_torso = np.array([30.0, -12.0])
    tau = J["left"].T @ w_hand["left"] + J["right"].T @ w_hand["right"] + J_torso_xy.T @ f_torso
    w, torso = solve_hand_and_torso_wrenches(J, tau, penalty, J_torso_xy, 1e-9)
    np.testing.assert_allclose(torso, [30.0, -12.0, 0.0], atol=1e-4)
    for s in SIDES:
        np.testing.assert_allclose(w[s], w_hand[s], atol=1e-4)
    # without the torso unknown the same torques are read as hand wrenches
    w0 = solve_hand_wrenches(J, tau, penalty)
    assert max(np.abs(w0[s] - w_hand[s]).max() for s in SIDES) > 1.0


def test_estimator_tick_solves_the_documented_least_squares():
    # the estimator fills its Jacobian rows in place; the result is `solve_hand_and_torso_wrenches`
    # on the hand Jacobians and the torso CoM's (J_lin - lever x J_ang) x, y rows of the same state
    import pinocchio as pin

    from hybrid_cola.mathutil import skew3

    rng = np.random.default_rng(3)
    est = HandWrenchEstimator()
    for k in range(3):  # the first tick only stores the momentum; the later ones solve
        p = _proprio(t_s=0.01 * k)
        p = Proprioception(p.t_s, 0.3 * rng.standard_normal(29), rng.standard_normal(29), p.quat_world_root_wxyz,
                           p.gyro_root_radps, p.gravity_root, p.joint_target_rad, p.joint_torque_Nm,
                           10.0 * rng.standard_normal(29), p.base_pos_world_m, p.base_lin_vel_world_mps)
        got = est.update(p)
    m, d, idx = est.model, est.observer.data, est.load_v_idx
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    J = {s: pin.getFrameJacobian(m, d, est.hand_frame_ids[s], frame)[:, idx] for s in SIDES}
    J6 = pin.getFrameJacobian(m, d, est.torso_frame_id, frame)[:, idx]
    lever = pin.updateFramePlacement(m, d, est.torso_frame_id).rotation @ est.torso_com_local_m
    J_torso_xy = (J6[:3] - skew3(lever) @ J6[3:])[:2]
    cfg = est.cfg
    want, torso = solve_hand_and_torso_wrenches(
        J, est.observer.residual[idx], wrench_penalty_matrix(cfg.force_regularisation, cfg.torque_regularisation, 0.0, 6),
        J_torso_xy, cfg.torso_force_regularisation)
    assert max(np.abs(want[s]).max() for s in SIDES) > 1.0  # a real load, not zeros on both sides
    for s in SIDES:
        np.testing.assert_allclose(got[s], want[s], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est.last_torso_force_world_N, torso, rtol=1e-9, atol=1e-9)


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="observer_gain_per_s"):
        ForceEstimatorConfig(observer_gain_per_s=0.0)
    with pytest.raises(ValueError, match="observer_gain_per_s \\* dt_s"):
        ForceEstimatorConfig(observer_gain_per_s=300.0, dt_s=0.005)
    with pytest.raises(ValueError, match="torque_regularisation"):
        ForceEstimatorConfig(torque_regularisation=-1.0)


def _held_robot_estimate(force_by_side_N: dict[str, np.ndarray], duration_s: float = 0.8, force_on_s: float = 0.4,
                         torso_force_N=(0.0, 0.0, 0.0), est: HandWrenchEstimator | None = None):
    """The G1 held in the air by a pelvis PD (xfrc on the pelvis: base rows only), joints held by a
    joint PD (200 Hz, torques clamped to the effort limits), a known force on each `*_rubber_hand`
    CoM and `torso_force_N` (3,) on the torso CoM from force_on_s. Returns (estimate side -> (6,),
    expected force side -> (3,), expected torque about the hand frame side -> (3,)); `est` (default:
    a new default estimator) holds the torso estimate afterwards."""
    scene = build_scene(SceneConfig(object_name=None))
    m, d = scene.model, scene.data
    limits = g1.load_g1().effort_limits_Nm
    kp, kd = 2.0 * limits, 0.02 * limits  # stable at 200 Hz down to the wrists
    d.qpos[2] += 0.3  # feet off the floor
    mujoco.mj_forward(m, d)
    q_ref = d.qpos[7:36].copy()
    pelvis = m.body("pelvis").id
    pos0, quat0 = d.qpos[0:3].copy(), d.qpos[3:7].copy()
    weight_N = float(m.body_subtreemass[pelvis]) * 9.81
    gyro_adr = int(m.sensor_adr[m.sensor("imu_gyro").id])
    est = HandWrenchEstimator() if est is None else est
    torso = m.body("torso_link").id
    rot_err = np.zeros(3)
    decimation = 2
    w = None
    for step in range(int(round(duration_s / m.opt.timestep))):
        t = step * m.opt.timestep
        if step % decimation == 0:
            R = quat_wxyz_to_matrix(d.qpos[3:7])
            proprio = Proprioception(
                t_s=t, joint_pos_rad=d.qpos[7:36].copy(), joint_vel_radps=d.qvel[6:35].copy(),
                quat_world_root_wxyz=d.qpos[3:7].copy(), gyro_root_radps=d.sensordata[gyro_adr:gyro_adr + 3].copy(),
                gravity_root=R.T @ np.array([0, 0, -1.0]), joint_target_rad=q_ref, joint_torque_Nm=d.ctrl[:29].copy(),
                joint_torque_applied_Nm=d.actuator_force[:29].copy(), base_pos_world_m=d.qpos[0:3].copy(),
                base_lin_vel_world_mps=d.qvel[0:3].copy())
            w = est.update(proprio)
            d.ctrl[:29] = np.clip(kp * (q_ref - d.qpos[7:36]) - kd * d.qvel[6:35], -limits, limits)
        d.xfrc_applied[:] = 0.0
        R = quat_wxyz_to_matrix(d.qpos[3:7])
        mujoco.mju_subQuat(rot_err, quat0, d.qpos[3:7])
        d.xfrc_applied[pelvis, :3] = 2000.0 * (pos0 - d.qpos[0:3]) - 200.0 * d.qvel[0:3] + [0.0, 0.0, weight_N]
        d.xfrc_applied[pelvis, 3:] = R @ (200.0 * rot_err - 5.0 * d.qvel[3:6])
        if t >= force_on_s:
            for s, b in zip(SIDES, scene.hand_body_ids):
                d.xfrc_applied[b, :3] = force_by_side_N[s]
            d.xfrc_applied[torso, :3] = torso_force_N
        mujoco.mj_step(m, d)
    torque = {s: np.cross(d.xipos[b] - d.site_xpos[h], force_by_side_N[s])
              for s, b, h in zip(SIDES, scene.hand_body_ids, scene.hand_site_ids)}
    return w, force_by_side_N, torque


def test_estimator_recovers_a_known_hand_force_in_simulation():
    force = {"left": np.array([20.0, 0.0, -10.0]), "right": np.array([-5.0, 10.0, -10.0])}
    w, f_true, t_true = _held_robot_estimate(force)
    for s in SIDES:
        # measured: errors <= 0.34 N, 0.05 N m; xfrc acts at the body CoM, 5 cm from the hand frame
        np.testing.assert_allclose(w[s][:3], f_true[s], atol=1.0)
        np.testing.assert_allclose(w[s][3:], t_true[s], atol=0.1)


def test_estimator_reads_about_zero_without_a_load():
    zero = {s: np.zeros(3) for s in SIDES}
    w, _, _ = _held_robot_estimate(zero, duration_s=0.4, force_on_s=1.0)
    for s in SIDES:
        assert np.linalg.norm(w[s][:3]) < 0.75  # measured 0.55 N at 200 Hz physics


@pytest.mark.parametrize("direction", [(1.0, 0.0), (0.0, 1.0)])
def test_a_push_on_the_torso_is_not_read_as_a_hand_force(direction):
    zero = {s: np.zeros(3) for s in SIDES}
    push_N = 30.0 * np.array([*direction, 0.0])
    w, _, _ = _held_robot_estimate(zero, torso_force_N=push_N,
                                   est=(est := HandWrenchEstimator()))
    hand_N = max(np.linalg.norm(w[s][:3]) for s in SIDES)
    assert hand_N < 2.5, w  # measured 0.3 N (forward), 1.8 N (sideways)
    # the torso estimate carries most of the push
    assert est.last_torso_force_world_N @ push_N / 30.0 > 18.0, est.last_torso_force_world_N  # measured 24, 20 N
    # without the torso unknown, the same push is read as hand forces of about 10 N or more
    w0, _, _ = _held_robot_estimate(zero, torso_force_N=push_N,
                                    est=HandWrenchEstimator(ForceEstimatorConfig(torso_force_regularisation=0.0)))
    assert max(np.linalg.norm(w0[s][:3]) for s in SIDES) > 8.0, w0
