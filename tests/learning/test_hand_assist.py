"""The expert's hand assist (`learning/hand_assist.py`): hand-computed torques, the expert's joint
channel, the hand Jacobians against finite differences, and the CLI switch."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybrid_cola import cli
from hybrid_cola.learning.expert import ExpertConfig, PrivilegedExpert
from hybrid_cola.learning.hand_assist import hand_assist_joint_correction_rad, hand_assist_torque_Nm
from hybrid_cola.learning.residual import ResidualActionConfig
from hybrid_cola.robots.g1 import JOINT_QPOS, JOINT_QVEL, NUM_JOINTS, load_g1
from hybrid_cola.sim import scene as sc
from hybrid_cola.sim.scene_state import hand_jacobians_world
from hybrid_cola.types import RobotCommand


def _two_hand_jacobians() -> np.ndarray:
    """Left hand moves 0.3 m/rad in x with joint 0, right hand 0.2 m/rad in y with joint 1 and 0.1 in x with joint 2."""
    jac = np.zeros((2, 3, NUM_JOINTS))
    jac[0, 0, 0] = 0.3
    jac[1, 1, 1] = 0.2
    jac[1, 0, 2] = 0.1
    return jac


def test_assist_torque_is_the_jacobian_transpose_of_half_the_share_per_hand():
    mask = np.ones(NUM_JOINTS, dtype=bool)
    # F = (10, -4) N, fraction 0.5: 2.5 N x and -1 N y per hand
    tau = hand_assist_torque_Nm(_two_hand_jacobians(), np.array([10.0, -4.0]), 0.5, mask)
    expected = np.zeros(NUM_JOINTS)
    expected[:3] = [0.3 * 2.5, 0.2 * -1.0, 0.1 * 2.5]
    np.testing.assert_allclose(tau, expected, atol=1e-12)
    # the vertical component is dropped; masked joints carry nothing; a NaN force gives zero
    np.testing.assert_allclose(hand_assist_torque_Nm(_two_hand_jacobians(), np.array([10.0, -4.0, 50.0]), 0.5, mask),
                               expected, atol=1e-12)
    mask[1] = False
    assert hand_assist_torque_Nm(_two_hand_jacobians(), np.array([10.0, -4.0]), 0.5, mask)[1] == 0.0
    assert np.all(hand_assist_torque_Nm(_two_hand_jacobians(), np.array([np.nan, 1.0]), 0.5, mask) == 0.0)
    # the correction divides by the residual stiffness (a zero stiffness gives zero)
    stiffness = np.full(NUM_JOINTS, 50.0)
    stiffness[2] = 0.0
    dq = hand_assist_joint_correction_rad(_two_hand_jacobians(), np.array([10.0, -4.0]), 0.5,
                                          np.ones(NUM_JOINTS, dtype=bool), stiffness)
    np.testing.assert_allclose(dq[:3], [0.75 / 50.0, -0.2 / 50.0, 0.0], atol=1e-12)


def test_expert_joint_channel_is_the_assist_in_action_units_and_zero_by_default():
    goal, oracle = RobotCommand(), RobotCommand(0.3, 0.0, 0.0, 0.72)
    force = np.array([10.0, -4.0])
    plain = PrivilegedExpert(ExpertConfig()).action(goal, oracle, force, 0.0, 0.02)
    assert np.count_nonzero(plain[:NUM_JOINTS]) == 0
    action_cfg = ResidualActionConfig(joint_scale_rad=0.05)
    expert = PrivilegedExpert(ExpertConfig(hand_assist_fraction=0.5), action_cfg)
    with pytest.raises(ValueError, match="hand_assist_fraction"):
        expert.action(goal, oracle, force, 0.0, 0.02)
    stiffness = np.full(NUM_JOINTS, 5.0)
    a = expert.action(goal, oracle, force, 0.0, 0.02, hand_jacobians_world=_two_hand_jacobians(),
                      arm_joint_mask=np.ones(NUM_JOINTS, dtype=bool), residual_stiffness_Nm_per_rad=stiffness)
    # dq = (0.75, -0.2, 0.25) / 5 rad = (0.15, -0.04, 0.05); / 0.05 rad per unit = (3 -> clipped 1, -0.8, 1.0)
    np.testing.assert_allclose(a[:3], [1.0, -0.8, 1.0], atol=1e-12)
    assert np.count_nonzero(a[3:NUM_JOINTS]) == 0
    np.testing.assert_array_equal(a[NUM_JOINTS:], plain[NUM_JOINTS:])  # the command part is unchanged
    with pytest.raises(ValueError, match="hand_assist_fraction"):
        ExpertConfig(hand_assist_fraction=-0.1)


def test_arm_joint_mask_holds_the_seven_joints_of_each_arm():
    g1 = load_g1()
    names = [n for n, arm in zip(g1.joint_names, g1.arm_joint_mask) if arm]
    assert len(names) == 14
    assert all(n.startswith(("left_", "right_")) and ("shoulder" in n or "elbow" in n or "wrist" in n) for n in names)


def test_hand_jacobians_match_finite_differences_of_the_hand_points():
    scene = sc.build_scene(sc.SceneConfig(object_name=None))
    m, d = scene.model, scene.data
    rng = np.random.default_rng(3)
    d.qpos[7:7 + NUM_JOINTS] += rng.uniform(-0.2, 0.2, NUM_JOINTS)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    jac = hand_jacobians_world(scene)
    assert jac.shape == (2, 3, NUM_JOINTS)
    q0 = d.qpos.copy()
    eps = 1e-6
    fd = np.zeros_like(jac)
    for j in range(NUM_JOINTS):
        for sign in (1.0, -1.0):
            d.qpos[:] = q0
            d.qpos[JOINT_QPOS.start + j] += sign * eps
            mujoco.mj_kinematics(m, d)
            for k, site_id in enumerate(scene.hand_site_ids):
                fd[k, :, j] += sign * d.site_xpos[site_id] / (2 * eps)
    np.testing.assert_allclose(jac, fd, atol=1e-6)
    assert JOINT_QVEL.stop - JOINT_QVEL.start == NUM_JOINTS
    # a hand moves with its own arm only, and never with a leg
    g1 = load_g1()
    legs = np.array(["hip" in n or "knee" in n or "ankle" in n for n in g1.joint_names])
    assert np.all(jac[:, :, legs] == 0.0)
    left_arm = g1.arm_joint_mask & np.array([n.startswith("left_") for n in g1.joint_names])
    assert np.all(jac[1][:, left_arm] == 0.0) and np.abs(jac[0][:, left_arm]).max() > 0.05


def test_cli_expert_hand_assist_sets_the_expert_and_refuses_the_goal_action(tmp_path):
    parser = cli.build_parser()
    args = parser.parse_args(["train", "teacher", "--expert-hand-assist", "0.8", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).env.expert == ExpertConfig(hand_assist_fraction=0.8)
    args = parser.parse_args(["train", "teacher", "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).env.expert.hand_assist_fraction == 0.0
    args = parser.parse_args(["train", "teacher", "--expert-hand-assist", "0.8", "--action", "goal",
                              "--run-dir", str(tmp_path)])
    with pytest.raises(cli.UsageError, match="--expert-hand-assist"):
        cli.train_config_from_args(args)
    assert cli.main(["train", "teacher", "--expert-hand-assist", "-1", "--run-dir", str(tmp_path)]) == cli.EXIT_USAGE
    args = parser.parse_args(["train", "teacher", "--expert-hand-assist", "1", "--expert-hand-assist-backward", "0",
                              "--run-dir", str(tmp_path)])
    assert cli.train_config_from_args(args).env.expert == ExpertConfig(hand_assist_fraction=1.0,
                                                                       hand_assist_backward_fraction=0.0)
    args = parser.parse_args(["train", "teacher", "--expert-hand-assist-backward", "0", "--run-dir", str(tmp_path)])
    with pytest.raises(cli.UsageError, match="needs --expert-hand-assist"):
        cli.train_config_from_args(args)


def test_training_env_expert_assists_through_the_arm_joints_only():
    """With hand_assist_fraction 1 the env's expert label carries a joint part on the arm joints whose
    residual torque K dq is J^T (F / 2) per hand (where unclipped); the command part is the plain expert's."""
    from hybrid_cola.learning.env import CollabEnv, CollabEnvConfig

    env = CollabEnv(CollabEnvConfig(duration_s=3.0, expert=ExpertConfig(hand_assist_fraction=1.0)), env_index=0)
    obs = env.reset(0)
    arm = env.arm_joint_mask
    checked = 0
    for _ in range(120):
        a = obs["expert"].astype(float)
        assert np.all(a[:NUM_JOINTS][~arm] == 0.0)
        sim = env.sim
        force = np.asarray(sim.last_partner_force[:2], float)
        if np.linalg.norm(force) > 1.0:
            tau = hand_assist_torque_Nm(hand_jacobians_world(sim.scene), force, 1.0, arm)
            free = np.abs(a[:NUM_JOINTS]) < 1.0
            np.testing.assert_allclose((sim.wbc.K_residual * a[:NUM_JOINTS] * env.cfg.action.joint_scale_rad)[free],
                                       tau[free], rtol=1e-4, atol=1e-4)
            assert np.abs(a[:NUM_JOINTS]).max() > 0.0
            checked += 1
        r = env.step(a)
        obs = r.obs
        if r.episode is not None:
            break
    assert checked > 10


def test_backward_share_applies_to_the_backward_heading_component_only():
    goal, oracle = RobotCommand(), RobotCommand()
    jac = np.zeros((2, 3, NUM_JOINTS))
    jac[:, 0, 0] = 0.2  # joint 0 moves both hands along world x
    jac[:, 1, 1] = 0.2  # joint 1 along world y
    inputs = dict(hand_jacobians_world=jac, arm_joint_mask=np.ones(NUM_JOINTS, dtype=bool),
                  residual_stiffness_Nm_per_rad=np.full(NUM_JOINTS, 100.0))
    action_cfg = ResidualActionConfig(joint_scale_rad=0.05)
    expert = PrivilegedExpert(ExpertConfig(hand_assist_fraction=1.0, hand_assist_backward_fraction=0.25), action_cfg)
    # heading +y (yaw pi/2): a world -y force (4 N) points backwards, a world +x force (2 N) to the right
    a = expert.action(goal, oracle, np.array([2.0, -4.0]), np.pi / 2, 0.02, **inputs)
    # torques: joint 0 = 2 hands x 0.2 x (1.0 x 2 N / 2) = 0.4 N m; joint 1 = 2 x 0.2 x (0.25 x -4 N / 2) = -0.2 N m
    np.testing.assert_allclose(a[:2] * 0.05 * 100.0, [0.4, -0.2], atol=1e-12)
    # pointing forwards, the full share
    a = expert.action(goal, oracle, np.array([2.0, 4.0]), np.pi / 2, 0.02, **inputs)
    np.testing.assert_allclose(a[:2] * 0.05 * 100.0, [0.4, 0.8], atol=1e-12)
    with pytest.raises(ValueError, match="hand_assist_backward_fraction"):
        ExpertConfig(hand_assist_backward_fraction=float("nan"))
