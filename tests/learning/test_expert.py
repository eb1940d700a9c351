"""The privileged expert (the teacher's behaviour-cloning label) and the BC schedule, hand-computed."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.learning.expert import ExpertConfig, PrivilegedExpert, expert_command_action
from hybrid_cola.learning.residual import ResidualActionConfig
from hybrid_cola.learning.train_config import BCConfig, TeacherTrainConfig
from hybrid_cola.types import RobotCommand

FOLLOWER_GOAL = RobotCommand()  # zero velocity, nominal root height 0.72 m


def test_expert_is_the_oracle_plus_the_partner_force_feedback():
    expert = PrivilegedExpert(ExpertConfig(force_integral_gain=0.0, force_gain=0.02, turning_force_velocity_limit_mps=None))
    oracle = RobotCommand(0.3, 0.0, 0.1, 0.69)
    # robot facing +y: a 10 N partner pull along world +y is 10 N straight ahead -> +0.2 m/s
    a = expert.action(FOLLOWER_GOAL, oracle, np.array([0.0, 10.0]), np.pi / 2, 0.02)
    assert a.shape == (33,) and np.count_nonzero(a[:29]) == 0  # no joint correction
    # cmd_scale (0.5, 0.3, 0.6, 0.15): (0.3 + 0.2) / 0.5, 0 / 0.3, 0.1 / 0.6, (0.69 - 0.72) / 0.15
    np.testing.assert_allclose(a[29:], [1.0, 0.0, 0.1 / 0.6, -0.2], atol=1e-12)
    # the force is felt only along its direction: a sideways pull (world -x = heading +y) moves vy
    a = expert.action(FOLLOWER_GOAL, RobotCommand(), np.array([-5.0, 0.0]), np.pi / 2, 0.02)
    np.testing.assert_allclose(a[29:31], [0.0, 0.1 / 0.3], atol=1e-12)
    # a pull beyond the action range is clipped, NaN forces are ignored
    assert expert.action(FOLLOWER_GOAL, oracle, np.array([100.0, 0.0]), 0.0, 0.02)[29] == 1.0
    a = expert.action(FOLLOWER_GOAL, oracle, np.array([np.nan, 0.0]), 0.0, 0.02)
    np.testing.assert_allclose(a[29], 0.3 / 0.5)


def test_expert_force_term_is_bounded_per_axis_when_a_limit_is_set():
    expert = PrivilegedExpert(ExpertConfig(force_gain=0.02, force_velocity_limit_mps=0.05))
    # heading 0: 10 N forward -> 0.2 m/s unbounded, 0.05 bounded; -1 N sideways -> -0.02 (inside the bound)
    a = expert.action(FOLLOWER_GOAL, RobotCommand(), np.array([10.0, -1.0]), 0.0, 0.02)
    scale = expert.action_cfg.cmd_scale
    np.testing.assert_allclose(a[29:31], [0.05 / scale[0], -0.02 / scale[1]])
    with pytest.raises(ValueError, match="force_velocity_limit_mps"):
        ExpertConfig(force_velocity_limit_mps=0.0)


def test_expert_turning_bound_applies_only_while_the_oracle_turns():
    assert ExpertConfig().turning_force_velocity_limit_mps == 0.05  # the shipped recipe
    expert = PrivilegedExpert(ExpertConfig(force_gain=0.02, turning_force_velocity_limit_mps=0.05,
                                           turning_yaw_rate_radps=0.05))
    scale = expert.action_cfg.cmd_scale
    force = np.array([10.0, 0.0])  # 10 N forward -> 0.2 m/s unbounded
    straight = expert.action(FOLLOWER_GOAL, RobotCommand(0.3, 0.0, 0.04, 0.72), force, 0.0, 0.02)
    turning = expert.action(FOLLOWER_GOAL, RobotCommand(0.3, 0.0, -0.06, 0.72), force, 0.0, 0.02)
    np.testing.assert_allclose([straight[29], turning[29]], [0.5 / scale[0], 0.35 / scale[0]])
    np.testing.assert_allclose(turning[31], -0.06 / scale[2])  # the yaw command itself is the oracle's
    for bad in ({"turning_force_velocity_limit_mps": -0.1}, {"turning_yaw_rate_radps": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ExpertConfig(**bad)


def test_expert_integral_accumulates_clamps_and_resets():
    expert = PrivilegedExpert(ExpertConfig(force_integral_gain=0.5, integral_limit_mps=0.15, force_gain=0.0))
    for k in range(3):  # 10 N for 3 x 0.02 s: i = 0.5 * 10 * 0.02 per step
        a = expert.action(FOLLOWER_GOAL, RobotCommand(), np.array([10.0, 0.0]), 0.0, 0.02)
        assert a[29] == pytest.approx(0.1 * (k + 1) / 0.5 if k < 1 else min(0.1 * (k + 1), 0.15) / 0.5)
    np.testing.assert_allclose(expert.integral_mps, [0.15, 0.0])
    expert.reset()
    np.testing.assert_array_equal(expert.integral_mps, [0.0, 0.0])


def test_expert_command_action_inverts_the_residual_command():
    from hybrid_cola.learning.residual import residual_command

    cfg = ResidualActionConfig()
    goal, target = RobotCommand(0.1, 0.0, 0.0, 0.70), RobotCommand(0.3, -0.1, 0.2, 0.65)
    a = expert_command_action(goal, target, cfg)
    np.testing.assert_allclose(residual_command(goal, a, cfg).as_array(), target.as_array(), atol=1e-12)
    with pytest.raises(ValueError, match="force_gain"):
        ExpertConfig(force_gain=-1.0)


def test_bc_expert_fraction_schedule_and_config_checks():
    bc = BCConfig(expert_fraction_start=1.0, expert_fraction_zero_at=0.5)
    assert [bc.expert_fraction(k, 10) for k in (0, 2, 5, 9)] == pytest.approx([1.0, 0.6, 0.0, 0.0])
    with pytest.raises(ValueError, match="expert_fraction_zero_at"):
        BCConfig(expert_fraction_zero_at=0.0)
    with pytest.raises(ValueError, match="bc_iterations"):
        TeacherTrainConfig(num_envs=1, bc_iterations=-1)
