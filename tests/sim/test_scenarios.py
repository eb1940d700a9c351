"""Scenarios, walk command schedules and the oracle command: references at chosen times."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.sim.scenarios import (
    SCENARIOS,
    RampSchedule,
    WalkCommandRanges,
    make_command_schedule,
    make_scenario,
    oracle_command,
)
from hybrid_cola.types import PartnerReference

GRID_S = np.arange(0.0, 20.0, 0.01)


def _ref_array(scenario, t_s: float) -> np.ndarray:
    r = scenario.reference(t_s)
    return np.array([r.vel_xy_object_mps[0], r.vel_xy_object_mps[1], r.yaw_rate_radps, r.end_height_m])


def _trajectory(scenario) -> np.ndarray:
    return np.array([_ref_array(scenario, t) for t in GRID_S])


def test_ramp_schedule_analytic():
    s = RampSchedule((0.0, 1.0, 2.0), ((0.0,), (1.0,), (-1.0,)), (0.5,))
    assert s.value(0.5)[0] == 0.0
    assert s.value(1.5)[0] == pytest.approx(0.25)
    assert s.value(2.0)[0] == pytest.approx(0.5)  # target 1 not reached before the switch
    assert s.value(3.0)[0] == pytest.approx(0.0)
    assert s.value(5.0)[0] == pytest.approx(-1.0)
    assert s.value(100.0)[0] == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="time"):
        s.value(-0.1)
    with pytest.raises(ValueError, match="knot_times_s"):
        RampSchedule((0.0, 0.0), ((0.0,), (1.0,)), (0.5,))


def test_unknown_scenario_message():
    with pytest.raises(ValueError, match="unknown scenario 'jog'; choose from stand, straight"):
        make_scenario("jog", seed=0)


def test_all_scenarios_settle_first_second():
    for name in SCENARIOS:
        scenario = make_scenario(name, seed=3)
        for t in (0.0, 0.5, 1.0):
            np.testing.assert_allclose(_ref_array(scenario, t), [0, 0, 0, 0.75], err_msg=name)
        assert scenario.terrain == ("slope" if name == "slope" else "flat")
        assert scenario.duration_s == 20.0


def test_straight_ramp_then_cruise():
    s = make_scenario("straight", seed=0, speed_mps=0.3)
    np.testing.assert_allclose(_ref_array(s, 1.2), [0.1, 0, 0, 0.75])  # 0.5 m/s^2 * 0.2 s
    np.testing.assert_allclose(_ref_array(s, 1.6), [0.3, 0, 0, 0.75])  # ramp done at 1 + 0.3/0.5
    np.testing.assert_allclose(_ref_array(s, 10.0), [0.3, 0, 0, 0.75])
    np.testing.assert_allclose(_ref_array(make_scenario("slope", seed=0), 10.0), [0.3, 0, 0, 0.75])


@pytest.mark.parametrize("name, expected", [
    ("stand", [0.0, 0.0, 0.0, 0.75]),
    ("backward", [-0.4, 0.0, 0.0, 0.75]),
    ("lateral", [0.0, 0.2, 0.0, 0.75]),
    ("turn", [0.2, 0.0, 0.3, 0.75]),
])
def test_motion_scenarios_cruise(name, expected):
    np.testing.assert_allclose(_ref_array(make_scenario(name, seed=0, speed_mps=0.4), 5.0), expected)


def test_turn_yaw_rate_ramps():
    s = make_scenario("turn", seed=0)
    assert s.reference(1.2).yaw_rate_radps == pytest.approx(0.1)  # 0.5 rad/s^2 * 0.2 s


def test_squat_height_profile():
    s = make_scenario("squat", seed=0)
    heights = {t: s.reference(t).end_height_m for t in (2.0, 3.0, 4.9, 6.0, 7.0, 11.0, 15.0)}
    expected = {2.0: 0.65, 3.0: 0.55, 4.9: 0.55, 6.0: 0.65, 7.0: 0.75, 11.0: 0.55, 15.0: 0.75}
    for t, h in expected.items():
        assert heights[t] == pytest.approx(h), t
    traj = _trajectory(s)
    np.testing.assert_allclose(traj[:, :3], 0.0)
    assert traj[:, 3].min() == pytest.approx(0.55)


def test_nominal_end_height_parameter():
    s = make_scenario("squat", seed=0, nominal_end_height_m=0.8)
    assert s.reference(0.5).end_height_m == pytest.approx(0.8)
    assert s.reference(4.0).end_height_m == pytest.approx(0.6)


def test_random_deterministic_per_seed_and_differs_between_seeds():
    a = _trajectory(make_scenario("random", seed=7))
    b = _trajectory(make_scenario("random", seed=7))
    c = _trajectory(make_scenario("random", seed=8))
    np.testing.assert_array_equal(a, b)
    assert np.max(np.abs(a - c)) > 0.05


def test_random_resamples_every_2s():
    s = make_scenario("random", seed=1)
    assert s.schedule.knot_times_s == (0.0, 1.0, 3.0, 5.0, 7.0, 9.0, 11.0, 13.0, 15.0, 17.0, 19.0)
    assert len(set(s.schedule.targets[1:])) == 10


@pytest.mark.parametrize("seed", range(5))
def test_random_ranges_and_rate_limits_respected(seed):
    traj = _trajectory(make_scenario("random", seed=seed))
    assert np.all(np.linalg.norm(traj[:, :2], axis=1) <= 0.5 + 1e-12)
    assert np.all(np.abs(traj[:, 2]) <= 0.4 + 1e-12)
    assert np.all((traj[:, 3] >= 0.5 - 1e-12) & (traj[:, 3] <= 0.85 + 1e-12))
    step = np.abs(np.diff(traj, axis=0))
    assert np.all(step[:, :3] <= 0.5 * 0.01 + 1e-9)  # acceleration <= 0.5 m/s^2 (rad/s^2)
    assert np.all(step[:, 3] <= 0.1 * 0.01 + 1e-9)  # height rate <= 0.1 m/s


def test_random_speed_limit_parameter():
    traj = _trajectory(make_scenario("random", seed=2, max_speed_mps=0.2, max_yaw_rate_radps=0.1))
    assert np.all(np.linalg.norm(traj[:, :2], axis=1) <= 0.2 + 1e-12)
    assert np.all(np.abs(traj[:, 2]) <= 0.1 + 1e-12)


def test_invalid_scenario_parameters():
    with pytest.raises(ValueError, match="speed_mps"):
        make_scenario("straight", seed=0, speed_mps=-0.1)
    with pytest.raises(ValueError, match="duration_s"):
        make_scenario("straight", seed=0, duration_s=0.0)


def test_walk_command_schedule():
    sched = make_command_schedule(seed=5)
    assert sched.schedule.knot_times_s == (0.0, 1.0, 5.0, 9.0, 13.0, 17.0)
    for t in (0.0, 0.99):
        np.testing.assert_allclose(sched.command(t).as_array(), [0, 0, 0, 0.72])
    traj = np.array([sched.command(t).as_array() for t in GRID_S])
    r = WalkCommandRanges()
    for i, (low, high) in enumerate((r.vx_mps, r.vy_mps, r.wz_radps, r.root_height_m)):
        assert np.all((traj[:, i] >= low - 1e-12) & (traj[:, i] <= high + 1e-12))
    again = np.array([make_command_schedule(seed=5).command(t).as_array() for t in GRID_S])
    np.testing.assert_array_equal(traj, again)
    other = np.array([make_command_schedule(seed=6).command(t).as_array() for t in GRID_S])
    assert np.max(np.abs(traj - other)) > 0.05
    # Near the end of a 4 s segment the command has reached its target (ramps take <= 1.6 s).
    np.testing.assert_allclose(sched.command(4.9).as_array(), sched.schedule.targets[1])


def test_walk_ranges_validation():
    with pytest.raises(ValueError, match="vx_mps"):
        WalkCommandRanges(vx_mps=(0.4, -0.3))


def test_oracle_command():
    ref = PartnerReference(np.array([0.3, 0.1]), 0.2, 0.65)
    cmd = oracle_command(ref, 0.72)
    np.testing.assert_allclose(cmd.as_array(), [0.3, 0.1, 0.2, 0.62])
    assert oracle_command(PartnerReference(np.zeros(2), 0.0, 0.5)).root_height_m == pytest.approx(0.55)
    assert oracle_command(PartnerReference(np.zeros(2), 0.0, 0.85)).root_height_m == pytest.approx(0.76)
    assert oracle_command(PartnerReference(np.zeros(2), 0.0, 0.75)).root_height_m == pytest.approx(0.72)
    # Rigid body: the robot 1 m behind the partner end moves sideways by -wz * 1 m.
    assert oracle_command(ref, lever_arm_m=1.0).vy_mps == pytest.approx(-0.1)


def test_turn_lever_arm_makes_the_robot_end_trail():
    """With lever arm D the partner end moves sideways at w * D: the robot end (D behind) then has
    no sideways velocity, v_robot_end = v_end + w x (-D x) = (v, w D - w D)."""
    s = make_scenario("turn", seed=0, turn_lever_arm_m=1.5)
    ref = s.reference(10.0)
    assert ref.yaw_rate_radps == pytest.approx(0.3)
    assert ref.vel_xy_object_mps[1] == pytest.approx(0.3 * 1.5)
    v_robot_end_y = ref.vel_xy_object_mps[1] - ref.yaw_rate_radps * 1.5
    assert v_robot_end_y == pytest.approx(0.0)
