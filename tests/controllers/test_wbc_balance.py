"""The WBC's balance layer: capture-point geometry, step adaptation, the disturbance observer, the
QP's fallback levels, the standing mode and a torso push survived in a short real episode."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hybrid_cola.controllers.wbc.config import CommandPreviewConfig, DisturbanceObserverConfig, StandConfig, WalkConfig, WBCConfig
from hybrid_cola.controllers.wbc.disturbance_observer import DisturbanceObserver
from hybrid_cola.controllers.wbc.support_polygon import (
    capture_point_xy,
    convex_hull_xy,
    depth_inside_m,
    double_support_hull_xy,
    lipm_omega_per_s,
)
from hybrid_cola.controllers.wbc.walk_reference import cubic_blend
from hybrid_cola.sim import scoring as metrics_mod
from hybrid_cola.sim.disturbance import ForceDisturbance
from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim, run_episode


def _foot(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    T[:2, 3] = x, y
    return T


# -- geometry ----------------------------------------------------------------------------------------
def test_capture_point_hand_computed():
    omega = lipm_omega_per_s(0.981)  # sqrt(9.81 / 0.981) = sqrt(10)
    assert omega == pytest.approx(math.sqrt(10.0))
    xi = capture_point_xy(np.array([0.1, -0.2, 0.9]), np.array([math.sqrt(10.0) * 0.05, 0.0, 1.0]), omega)
    np.testing.assert_allclose(xi, [0.15, -0.2])
    with pytest.raises(ValueError, match="com_height_m"):
        lipm_omega_per_s(0.0)


def test_double_support_polygon_and_depth():
    # feet 0.2 m long, 0.1 m wide, centred at y = +-0.1: the hull is the box x in [-0.1, 0.1], y in [-0.15, 0.15]
    hull = double_support_hull_xy(_foot(0.0, 0.1), _foot(0.0, -0.1), 0.1, 0.05)
    assert len(hull) == 4
    assert depth_inside_m(np.zeros(2), hull) == pytest.approx(0.1)  # nearest edges: the toes and heels
    assert depth_inside_m(np.array([0.0, 0.12]), hull) == pytest.approx(0.03)
    assert depth_inside_m(np.array([0.15, 0.0]), hull) == pytest.approx(-0.05)  # 5 cm beyond the toe line
    # rotated feet: a quarter turn swaps the roles of x and y
    hull_r = double_support_hull_xy(_foot(-0.1, 0.0, math.pi / 2), _foot(0.1, 0.0, math.pi / 2), 0.1, 0.05)
    assert depth_inside_m(np.array([0.0, 0.15]), hull_r) == pytest.approx(-0.05)


def test_convex_hull_drops_inner_and_collinear_points():
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5], [0.5, 0.0]])
    hull = convex_hull_xy(pts)
    assert sorted(map(tuple, hull)) == [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]
    # counter-clockwise: positive signed area
    x, y = hull[:, 0], hull[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(1.0)


def test_cubic_blend_endpoints():
    p0, v0, p1 = np.array([0.0, 1.0]), np.array([0.2, 0.0]), np.array([0.1, 0.0])
    p, v, _ = cubic_blend(p0, v0, p1, 0.5, 0.0)
    np.testing.assert_allclose(p, p0)
    np.testing.assert_allclose(v, v0)
    p, v, a = cubic_blend(p0, v0, p1, 0.5, 0.5)
    np.testing.assert_allclose(p, p1)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    p, v, a = cubic_blend(p0, v0, p1, 0.5, 2.0)  # held after the blend
    np.testing.assert_allclose(p, p1)
    np.testing.assert_allclose(a, 0.0)
    # the derivative of the position is the velocity (finite difference)
    h = 1e-6
    pa, va, _ = cubic_blend(p0, v0, p1, 0.5, 0.2)
    pb, _, _ = cubic_blend(p0, v0, p1, 0.5, 0.2 + h)
    np.testing.assert_allclose((pb - pa) / h, va, atol=1e-5)


# -- step adaptation ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def walk_reference():
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController

    return QPWholeBodyController(WBCConfig(walk=WalkConfig(step_dcm_gain=1.5, step_dcm_deadband_m=0.03))).walk


def test_step_offset_dead_band_and_direction(walk_reference):
    wr = walk_reference
    np.testing.assert_allclose(wr._heading_step_offset(np.array([0.02, 0.01]), 0.0), 0.0)  # inside the dead-band
    # 5 cm forward error: (0.05 - 0.03) x 1.5 = 3 cm longer step, forward
    np.testing.assert_allclose(wr._heading_step_offset(np.array([0.05, 0.0]), 0.0), [0.03, 0.0, 0.0])
    # the same world error seen by a robot heading +y (yaw 90 deg) is a step to its right (-y heading)
    np.testing.assert_allclose(wr._heading_step_offset(np.array([0.05, 0.0]), math.pi / 2), [0.0, -0.03, 0.0], atol=1e-12)
    np.testing.assert_allclose(wr._heading_step_offset(np.array([0.05, 0.0]), 0.0, gain=3.0), [0.06, 0.0, 0.0])


def test_swing_landing_offset_dead_band_direction_and_limits():
    from hybrid_cola.controllers.wbc.footstep_edits import swing_landing_offset

    wc = WalkConfig(swing_dcm_gain=2.0, swing_dcm_deadband_m=0.03, swing_dcm_max_m=0.10, min_feet_spacing_m=0.14)
    stance, landing = _foot(0.0, -0.1), _foot(0.1, 0.1)  # right stance, left landing 0.2 m to its left
    np.testing.assert_allclose(swing_landing_offset(np.array([0.02, 0.0]), stance, landing, True, wc), 0.0)
    # 5 cm forward: (0.05 - 0.03) x 2 = 4 cm forward
    np.testing.assert_allclose(swing_landing_offset(np.array([0.05, 0.0]), stance, landing, True, wc), [0.04, 0.0])
    # 20 cm back: 0.34 m, cut to swing_dcm_max_m
    np.testing.assert_allclose(swing_landing_offset(np.array([-0.2, 0.0]), stance, landing, True, wc), [-0.10, 0.0])
    # 5 cm inwards (towards the stance foot): 4 cm allowed, the landing stays 0.16 >= 0.14 m to the side
    np.testing.assert_allclose(swing_landing_offset(np.array([0.0, -0.05]), stance, landing, True, wc), [0.0, -0.04])
    # 8 cm inwards: 10 cm asked, 6 cm allowed (0.20 - 0.14)
    np.testing.assert_allclose(swing_landing_offset(np.array([0.0, -0.08]), stance, landing, True, wc), [0.0, -0.06],
                               atol=1e-12)
    # a right landing on the other side of a left stance: inwards is +y
    np.testing.assert_allclose(swing_landing_offset(np.array([0.0, 0.08]), _foot(0.0, 0.1), _foot(0.1, -0.1), False, wc),
                               [0.0, 0.06], atol=1e-12)


def test_lateral_steps_keep_the_feet_apart_and_the_speed(walk_reference):
    import placo

    from hybrid_cola.controllers.wbc.footstep_edits import keep_feet_apart
    from hybrid_cola.controllers.wbc.walk_reference import LEFT

    wr = walk_reference
    spacing, min_m, dy = wr.cfg.walk.feet_spacing_m, wr.cfg.walk.min_feet_spacing_m, -0.1
    wr.planner.configure(0.0, dy, 0.0, 6)  # walk right, the left (trailing) foot first
    footsteps = wr.planner.plan(LEFT, _foot(0.0, spacing / 2), _foot(0.0, -spacing / 2))
    supports = placo.FootstepsPlanner.make_supports(footsteps, 0.0, True, True, True)
    planned = [(str(f.side), np.array(f.frame)[:2, 3].copy()) for f in footsteps]
    keep_feet_apart(supports, wr.cfg.walk)
    after = []  # the footsteps in order, each once (a double support repeats its neighbours')
    for i in range(len(supports)):
        for f in supports[i].footsteps:
            item = (str(f.side), np.array(f.frame)[:2, 3].copy())
            if not any(item[0] == a[0] and np.allclose(item[1], a[1]) for a in after):
                after.append(item)
    assert [side for side, _ in after] == [side for side, _ in planned]
    # PlaCo alternates spacing + dy = 0.10 m (left, trailing) and spacing - dy = 0.30 m (right, leading)
    assert abs(planned[2][1][1] - planned[1][1][1] - (spacing + dy)) < 1e-9
    gaps = [abs(a[1][1] - b[1][1]) for a, b in zip(after, after[1:])]
    assert min(gaps) >= min_m - 1e-9 and min(gaps[1:-1]) < spacing  # pushed out to min_m, not further
    for (side, p_planned), (_, p_after) in zip(planned, after):
        if side == "right":  # the leading foot keeps PlaCo's place: the lateral speed is kept
            np.testing.assert_allclose(p_after, p_planned, atol=1e-12)
    assert after[-2][1][1] < planned[0][1][1] + 3 * dy  # four steps moved the feet > 0.3 m right


def test_zero_command_threshold(walk_reference):
    st = StandConfig()
    assert walk_reference.is_zero_command(st.max_speed_mps, -st.max_speed_mps, st.max_yaw_rate_radps)
    assert not walk_reference.is_zero_command(2 * st.max_speed_mps, 0.0, 0.0)
    assert not walk_reference.is_zero_command(0.0, 0.0, 2 * st.max_yaw_rate_radps)


def test_stand_config_checks():
    with pytest.raises(ValueError, match="exit_margin_m"):
        StandConfig(enter_margin_m=0.01, exit_margin_m=0.02)
    with pytest.raises(ValueError, match="com_blend_s"):
        StandConfig(com_blend_s=float("nan"))
    with pytest.raises(ValueError, match="step_dcm_gain"):
        WalkConfig(step_dcm_gain=-1.0)


# -- disturbance observer ----------------------------------------------------------------------------
def test_observer_converges_to_an_unmodelled_force():
    m, dt, F = 35.0, 0.01, np.array([20.0, -10.0, 50.0])
    obs = DisturbanceObserver(DisturbanceObserverConfig(time_constant_s=0.1, horizontal_only=True), m, dt)
    v = np.zeros(3)
    for _ in range(200):  # 2 s = 20 time constants
        # the QP predicts the acceleration of the force it knows; the rest shows in the measurement
        obs.set_prediction(obs.force_N / m)
        v = v + dt * F / m
        obs.update(v)
    np.testing.assert_allclose(obs.force_N, [20.0, -10.0, 0.0], atol=1e-3)  # z left to the height task


def test_observer_limit_and_disabled():
    m, dt = 35.0, 0.01
    obs = DisturbanceObserver(DisturbanceObserverConfig(time_constant_s=0.01, max_force_N=30.0), m, dt)
    v = np.zeros(3)
    for _ in range(50):
        obs.set_prediction(np.zeros(3))
        v = v + dt * np.array([100.0, 0.0, 0.0]) / m
        obs.update(v)
    assert np.linalg.norm(obs.force_N) == pytest.approx(30.0)
    off = DisturbanceObserver(DisturbanceObserverConfig(enabled=False), m, dt)
    off.update(np.zeros(3))
    off.set_prediction(np.zeros(3))
    off.update(np.ones(3))
    np.testing.assert_allclose(off.force_N, 0.0)
    with pytest.raises(ValueError, match="time_constant_s"):
        DisturbanceObserverConfig(time_constant_s=0.0)


# -- QP fallback levels ------------------------------------------------------------------------------
def test_qp_degrades_through_its_levels(monkeypatch):
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController
    from hybrid_cola.controllers.wbc.dynamics_qp import SOLVE_LEVELS
    from hybrid_cola.types import RobotCommand

    wbc = QPWholeBodyController()
    qp = wbc.qp
    state_q = wbc.q_init_pin.copy()
    from hybrid_cola.controllers.wbc.controller import MeasuredState

    state = MeasuredState(q_pin=state_q, v_pin=np.zeros(35), foot_force_N={"left": 150.0, "right": 150.0})
    tau_nominal = wbc.step(state, RobotCommand(0.0, 0.0, 0.0, wbc.root_height0_m))
    assert qp.last_level == "nominal" and np.isfinite(tau_nominal).all()

    big = 10.0 * qp.effort_limits_Nm
    results = iter([None, None, big])  # nominal and soft stance fail; without torque limits: too big
    monkeypatch.setattr(qp, "_qp_torques", lambda: next(results))
    tau = qp._solve_degrading(wbc.last_targets)
    assert qp.last_level == "no_torque_limits"
    np.testing.assert_allclose(tau, qp.effort_limits_Nm)  # clipped to the limits
    assert all(qp.stance.values())  # the stance tasks are hard again

    monkeypatch.setattr(qp, "_qp_torques", lambda: None)
    tau = qp._solve_degrading(wbc.last_targets)
    assert qp.last_level == "joint_pd" and np.isfinite(tau).all()
    assert np.all(np.abs(tau) <= qp.effort_limits_Nm + 1e-12)
    assert qp.predicted_com_acc_mps2() is None
    assert [qp.level_counts[k] for k in SOLVE_LEVELS] == [1, 0, 1, 1]


# -- instantaneous velocity errors -------------------------------------------------------------------
def test_instantaneous_errors_hand_computed():
    # the robot sways +-0.1 m/s sideways around the reference: the gait average hides it, the
    # instantaneous error is 0.1 m/s at every sample
    n = 100
    sway = 0.1 * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    log = {"vel_robot_xy_world_mps": np.stack([np.full(n, 0.3), sway], axis=1),
           "vel_ref_xy_world_mps": np.tile([0.3, 0.0], (n, 1)),
           "yaw_rate_robot_radps": np.full(n, 0.25), "yaw_rate_ref_radps": np.full(n, 0.2)}
    out = metrics_mod.instantaneous_velocity_errors(log, skip_s=0.5, dt_s=0.02)
    assert out["lin_vel_err_inst_mps"] == pytest.approx(0.1)
    assert out["yaw_rate_err_inst_radps"] == pytest.approx(0.05)


# -- real, short episodes ----------------------------------------------------------------------------
@pytest.mark.parametrize("state, creep_bound_m", [("true", 0.01), ("estimated", 0.015)])
def test_standing_mode_takes_no_step(state, creep_bound_m):
    r = run_episode(EpisodeConfig(controller="wbc", scenario="stand", object=None, duration_s=5.0, suite="push", state=state))
    assert not r.fell, r.failure_reason
    assert r.metrics["steps"] == 0.0
    # after the first second (the trunk takes the walk's forward lean), the pelvis holds its place;
    # on the estimate it also moves with the IMU's roll / pitch error (0.005 rad, correlated over
    # 2 s: ~0.7 m x that at the pelvis)
    pos = r.log["base_pos_world_m"][r.log["t_s"] >= 1.0]
    assert np.linalg.norm(pos[-1] - pos[0]) < creep_bound_m


def test_without_standing_mode_it_steps_in_place():
    cfg = EpisodeConfig(controller="wbc", scenario="stand", object=None, duration_s=3.0, suite="push",
                        wbc=WBCConfig(stand=StandConfig(enabled=False)))
    r = run_episode(cfg)
    assert not r.fell and r.metrics["steps"] >= 4


def test_torso_push_of_20_N_is_survived_and_estimated():
    cfg = EpisodeConfig(controller="wbc", scenario="stand", object=None, duration_s=4.0, suite="push",
                        disturbance=ForceDisturbance("torso", (1.0, 0.0, 0.0), 0.0, 20.0, 1.0, 0.5))
    sim = EpisodeSim(cfg)
    while not sim.physics_step():
        pass
    r = sim.result()
    assert not r.fell, r.failure_reason
    # the observer's estimate of the steady push (it is taken to act at the torso frame)
    assert 12.0 < sim.wbc.disturbance.force_N[0] < 30.0
    # and the robot leans into it: the CoM reference moved backwards
    assert sim.wbc._lean_xy_m[0] < -0.02


def test_the_fast_gait_walks_a_forward_command_of_0_9_m_per_s():
    """6 s with the goal 0.9 m/s straight after the settling second (rate-limited to it): no fall,
    the short single support in use, and the pelvis over the last 1.5 s at >= 0.65 m/s (0.35 s
    single support and the 0.55 m/s clamp: at most 0.55)."""
    from hybrid_cola.sim.scenarios import WalkCommandRanges

    held = WalkCommandRanges(vx_mps=(0.9, 0.9), vy_mps=(0.0, 0.0), wz_radps=(0.0, 0.0), root_height_m=(0.72, 0.72))
    sim = EpisodeSim(EpisodeConfig(controller="wbc", scenario="walk", object=None, seed=0, duration_s=6.0, suite="walk",
                                   walk_ranges=held))
    t0_s = x0_m = None
    while not sim.physics_step():
        if t0_s is None and sim.t_s >= 4.5:
            t0_s, x0_m = sim.t_s, float(sim.scene.data.qpos[0])
    assert not sim.result().fell, sim.result().failure_reason
    assert sim.wbc.walk.fast_gait and sim.wbc.walk.step_period_s == pytest.approx(0.345)
    assert (float(sim.scene.data.qpos[0]) - x0_m) / (sim.t_s - t0_s) >= 0.65


def test_plans_use_the_commanded_pendulum_height():
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController

    wr = QPWholeBodyController().walk
    first = wr.walk
    wr.advance(0.01, 0.0, 0.0, 0.0, pendulum_height_m=wr.cfg.walk.com_height_m + 0.005)  # within 1 cm: kept
    assert wr.walk is first
    targets = wr.advance(0.01, 0.0, 0.0, 0.0, com_z_offset_m=-0.1, pendulum_height_m=wr.cfg.walk.com_height_m - 0.1)
    assert wr.walk is not first and wr.params.walk_com_height == pytest.approx(wr.cfg.walk.com_height_m - 0.1)
    # the CoM reference height is the walk's height plus the offset, whatever the plan's pendulum
    assert targets.com_pos_m[2] == pytest.approx(wr.cfg.walk.com_height_m - 0.1)


def test_fast_forward_commands_switch_to_the_short_single_support_with_hysteresis():
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController

    # the command itself, not its preview (a jump to 0.45 m/s would preview at 0.6)
    wr = QPWholeBodyController(replace(WBCConfig(), command_preview=CommandPreviewConfig(lead_s=0.0))).walk
    wc = wr.cfg.walk
    normal_s, fast_s = wc.single_support_duration_s, wc.fast_single_support_duration_s  # 0.35, 0.30 s
    generators = [wr.walk]

    def tick(vx_mps: float) -> tuple[bool, float, float]:
        wr.advance(0.01, vx_mps, 0.0, 0.0)
        if wr.walk is not generators[-1]:
            generators.append(wr.walk)
        return wr.fast_gait, wr.params.single_support_duration, wr.step_period_s

    assert tick(0.45) == (False, normal_s, pytest.approx(normal_s * (1.0 + wc.double_support_ratio)))
    assert tick(wc.fast_vx_mps) == (True, fast_s, pytest.approx(fast_s * 1.15))  # 0.345 s per step
    assert len(generators) == 2  # a new PlaCo generator plans with the new timing
    np.testing.assert_allclose(wr.step_command(1.0, 0.0, 0.0), [0.345, 0.0, 0.0])  # 1 m/s x 0.345 s
    assert tick(0.45)[0] and tick(wc.fast_vx_exit_mps)[0]  # between the thresholds: kept
    assert tick(wc.fast_vx_exit_mps - 0.01) == (False, normal_s, pytest.approx(0.4025))
    assert tick(-0.6)[0] is False and len(generators) == 3  # backwards: never the fast gait


def test_box_step_clip_keeps_each_component_and_placo_takes_the_step_whole(walk_reference):
    from hybrid_cola.controllers.wbc.walk_reference import LEFT

    wr = walk_reference
    wc = wr.cfg.walk
    assert wc.step_clip == "box"
    # each component to its own limit: 0.40 m, 0.25 m back, 0.12 m, 0.35 rad
    np.testing.assert_allclose(wr.clip_step(np.array([0.5, -0.2, 0.4])), [0.4, -0.12, 0.35])
    np.testing.assert_allclose(wr.clip_step(np.array([-0.3, 0.05, -0.1])), [-0.25, 0.05, -0.1])
    # full dx and full dtheta together: PlaCo's conic clip would halve both (0.2 m, 0.175 rad);
    # with the box clip the left foot lands 0.4 m ahead of the right one, spacing + 0.05 x dtheta
    # (PlaCo's walk_dtheta_spacing) to its left, turned by 0.35 rad
    spacing = wc.feet_spacing_m
    wr.planner.configure(*wr.clip_step(np.array([0.4, 0.0, 0.35])), 4)
    footsteps = wr.planner.plan(LEFT, _foot(0.0, spacing / 2), _foot(0.0, -spacing / 2))
    T_first = np.array(footsteps[2].frame)
    assert math.atan2(T_first[1, 0], T_first[0, 0]) == pytest.approx(0.35, abs=1e-9)
    np.testing.assert_allclose(T_first[:2, 3], [0.4, -spacing / 2 + spacing + 0.05 * 0.35], atol=1e-9)
    with pytest.raises(ValueError, match="step_clip"):
        WalkConfig(step_clip="ellipse")


def test_fast_gait_thresholds_are_validated():
    with pytest.raises(ValueError, match="fast_vx_exit_mps"):
        WalkConfig(fast_vx_mps=0.4, fast_vx_exit_mps=0.5)
    with pytest.raises(ValueError, match="fast_single_support_duration_s"):
        WalkConfig(fast_single_support_duration_s=0.05)


def test_standing_waits_for_a_lasting_zero_command():
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController

    wr = QPWholeBodyController().walk
    dt = 0.01

    def tick(vx: float) -> None:  # the capture point where the plan has it (perfect tracking)
        wr.advance(dt, vx, 0.0, 0.0, dcm_world_xy=np.asarray(wr.trajectory.get_p_world_DCM(wr.t_s, wr.plan_omega_per_s)))

    tick(0.0)
    assert wr.standing  # an episode starts standing
    for _ in range(100):
        tick(0.2)
    assert not wr.standing
    for _ in range(int(0.8 * wr.cfg.stand.enter_after_s / dt)):
        tick(0.0)
        assert not wr.standing  # a short pause: it keeps stepping
    for _ in range(300):
        tick(0.0)
    assert wr.standing


def test_a_capture_point_near_the_edge_starts_a_step_towards_it():
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController

    wr = QPWholeBodyController().walk
    T_l, T_r = np.array(wr.trajectory.get_T_world_left(0.0)), np.array(wr.trajectory.get_T_world_right(0.0))
    mid = 0.5 * (T_l[:2, 3] + T_r[:2, 3])
    toe_x = mid[0] + 0.5 * wr.cfg.walk.foot_length_m  # the front edge of the double-support polygon
    margin = wr.cfg.stand.exit_margin_m
    wr.advance(0.01, 0.0, 0.0, 0.0, dcm_world_xy=mid)
    assert wr.standing
    for _ in range(10):  # farther inside than the exit margin: it keeps standing
        wr.advance(0.01, 0.0, 0.0, 0.0, dcm_world_xy=np.array([toe_x - margin - 0.01, mid[1] + 0.02]))
    assert wr.standing
    # closer to the front edge than the margin (still inside), a little to the left: a step, left foot first, forwards
    wr.advance(0.01, 0.0, 0.0, 0.0, dcm_world_xy=np.array([toe_x - 0.5 * margin, mid[1] + 0.02]))
    assert not wr.standing
    t_land = wr.t_s + wr.cfg.stand.start_ds_ratio * wr.cfg.walk.single_support_duration_s + wr.cfg.walk.single_support_duration_s
    left_x = float(wr.trajectory.get_T_world_left(t_land + 0.02)[0, 3])
    right_x = float(wr.trajectory.get_T_world_right(t_land + 0.02)[0, 3])
    assert left_x > T_l[0, 3] + 0.05 and abs(right_x - T_r[0, 3]) < 1e-6


@pytest.mark.parametrize("compensate", [True, False])
def test_the_step_planner_sees_the_capture_point_less_the_applied_lean(monkeypatch, compensate):
    """Leaning into a steady load is not a capture-point error: the walk reference gets the
    measured capture point less the lean given to the CoM reference (planner_load_compensation)."""
    from hybrid_cola.controllers.wbc.controller import MeasuredState, QPWholeBodyController
    from hybrid_cola.types import RobotCommand

    wbc = QPWholeBodyController(replace(WBCConfig(), planner_load_compensation=compensate))
    seen = []
    advance = wbc.walk.advance

    def spy(*args, **kwargs):
        seen.append(np.array(kwargs["dcm_world_xy"], dtype=float))
        return advance(*args, **kwargs)

    monkeypatch.setattr(wbc.walk, "advance", spy)
    push = {"left": np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0]), "right": np.array([15.0, 0.0, 0.0, 0.0, 0.0, 0.0])}
    state = MeasuredState(q_pin=wbc.q_init_pin.copy(), v_pin=np.zeros(35), foot_force_N={"left": 150.0, "right": 150.0},
                          hand_wrench_world=push)
    for _ in range(20):
        wbc.step(state, RobotCommand(0.0, 0.0, 0.0, wbc.root_height0_m))
    lean = wbc._lean_xy_m.copy()
    assert lean[0] < -0.01  # a forward pull on the hands leans the CoM back
    expected = wbc.dcm_world_xy - lean if compensate else wbc.dcm_world_xy
    np.testing.assert_allclose(seen[-1], expected, atol=1e-12)
