"""One short closed-loop episode (scene + partner + QP WBC), failure handling and scoring."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola import registry
from hybrid_cola.sim import episode as episode_mod
from hybrid_cola.sim.disturbance import ForceDisturbance
from hybrid_cola.sim.episode import EpisodeConfig, run_episode
from hybrid_cola.sim.scenarios import WalkCommandRanges
from hybrid_cola.sim.scene import SceneConfig
from hybrid_cola.sim.scoring import moving_average, score
from hybrid_cola.sim.termination import CheckedStepper


@pytest.fixture(scope="module")
def carry_result():
    return run_episode(EpisodeConfig(scenario="straight", object="box", duration_s=4.0, seed=0))


def test_short_carry_episode_does_not_fall(carry_result):
    r = carry_result
    assert not r.fell, r.failure_reason
    assert r.sim_time_s == pytest.approx(4.0, abs=0.01)
    # the robot walked forward with the partner (0.3 m/s after a 1 s settle and a 0.6 s ramp)
    x = r.log["base_pos_world_m"][:, 0]
    assert x[-1] - x[0] > 0.4
    m = r.metrics
    assert 0.0 <= m["lin_vel_err_mps"] < 0.2
    assert 0.0 <= m["height_err_m"] < 0.05
    # the partner carries about its share and pushes/pulls a little horizontally
    assert 0.0 < m["partner_force_N"] < 40.0
    fz = r.log["force_partner_z_N"][int(1.0 / 0.02):]
    assert 15.0 < np.mean(fz) < 60.0


def test_log_shapes_and_rates(carry_result):
    log = carry_result.log
    n = len(log["t_s"])
    assert n == pytest.approx(4.0 / 0.02, abs=1)
    assert log["vel_robot_xy_world_mps"].shape == (n, 2)
    assert log["force_partner_xy_N"].shape == (n, 2)
    np.testing.assert_allclose(np.diff(log["t_s"]), 0.02, atol=1e-9)


def test_moving_average_hand_computed():
    x = np.array([0.0, 3.0, 6.0, 9.0])
    np.testing.assert_allclose(moving_average(x, 2), [0.0, 1.5, 4.5, 7.5])
    np.testing.assert_allclose(moving_average(x, 1), x)


def test_score_uses_window_and_skip():
    """Robot 0.1 m/s slower than a constant 0.3 m/s reference: error 0.1 whatever the window."""
    n = 200
    cfg = EpisodeConfig(scenario="straight", object=None, suite="carry")
    log = {
        "t_s": np.arange(n) * 0.02,
        "vel_robot_xy_world_mps": np.tile([0.2, 0.0], (n, 1)),
        "vel_ref_xy_world_mps": np.tile([0.3, 0.0], (n, 1)),
        "yaw_rate_robot_radps": np.zeros(n),
        "yaw_rate_ref_radps": np.full(n, 0.05),
    }
    m = score(log, cfg.settle_s, cfg.log_dt_s, cfg.velocity_window_s)
    assert m["lin_vel_err_mps"] == pytest.approx(0.1)
    assert m["yaw_rate_err_radps"] == pytest.approx(0.05)
    assert m["height_err_m"] is None and m["partner_force_N"] is None
    # a log shorter than the settling period has no metrics
    short = {k: v[:10] for k, v in log.items()}
    assert score(short, cfg.settle_s, cfg.log_dt_s, cfg.velocity_window_s)["lin_vel_err_mps"] is None


def test_qp_failure_ends_the_episode_with_a_reason(monkeypatch):
    from hybrid_cola.controllers.wbc.controller import QPFailure, QPWholeBodyController

    calls = {"n": 0}
    original = QPWholeBodyController.step

    def failing_step(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 50:
            raise QPFailure("QP failed (injected)")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(QPWholeBodyController, "step", failing_step)
    r = run_episode(EpisodeConfig(scenario="stand", object=None, duration_s=2.0))
    assert r.fell
    assert "QP failed (injected)" in r.failure_reason
    assert r.sim_time_s == pytest.approx(50 * EpisodeConfig().wbc.control_dt_s, abs=0.01)


def test_nan_state_is_a_divergence(monkeypatch):
    original = episode_mod.EpisodeSim.failure
    calls = {"n": 0}

    def poisoned(self):
        calls["n"] += 1
        if calls["n"] == 20:
            self.scene.data.qvel[0] = np.nan
        return original(self)

    monkeypatch.setattr(episode_mod.EpisodeSim, "failure", poisoned)
    r = run_episode(EpisodeConfig(scenario="stand", object=None, duration_s=1.0))
    assert r.fell and "diverged" in r.failure_reason


def test_mujoco_auto_reset_is_a_divergence():
    """A 1e15 N push: MuJoCo warns "huge value in QACC", resets the state (finite, standing) and
    goes on; the episode ends there as a failure instead of going on from the reset state."""
    from hybrid_cola.sim.disturbance import ForceDisturbance

    push = ForceDisturbance(target="torso", direction_world=(0.0, 0.0, 1.0), start_N=1e15, end_N=1e15,
                            ramp_start_s=0.1, ramp_duration_s=0.0)
    r = run_episode(EpisodeConfig(scenario="stand", object=None, duration_s=2.0, disturbance=push))
    assert r.fell
    assert r.failure_reason == "diverged: MuJoCo bad QACC at DOF 0 (floating_base) at t=0.10 s"
    assert r.sim_time_s == pytest.approx(0.105)  # after the step from 0.1 s; MuJoCo's data.time was reset
    assert len(r.log["t_s"]) == 5  # 50 Hz rows from t = 0 to 0.08 s: none after the reset


def test_checked_stepper_reports_each_divergence_and_names_the_joint():
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint name="hinge" type="hinge"/><geom size=".01" mass="1e-6" pos=".02 0 0"/>'
        '</body></worldbody><actuator><motor joint="hinge"/></actuator></mujoco>')
    data = mujoco.MjData(model)
    stepper = CheckedStepper(model, data)
    data.ctrl[0] = 1.0
    assert [stepper.step() for _ in range(3)] == [None] * 3
    data.ctrl[0] = 1e9  # qacc ~ 1e9 / 4e-10 kg m^2: above MuJoCo's 1e10 limit
    assert stepper.step() == "diverged: MuJoCo bad QACC at DOF 0 (hinge)"
    assert data.qpos[0] == 0.0 and data.ctrl[0] == 0.0  # MuJoCo reset the state
    assert stepper.step() is None
    data.ctrl[0] = 1e9  # again: the reset cleared the counter, which goes back to 1; the clock shows it
    assert stepper.step() is not None and stepper.step() is None
    data.qvel[0] = np.inf
    assert stepper.step() == "diverged: MuJoCo bad QVEL at DOF 0 (hinge)"
    data.qpos[0] = np.nan
    assert stepper.step().startswith("diverged: MuJoCo bad QPOS at qpos 0 (hinge)")
    data.ctrl[0] = np.nan  # a bad control is zeroed by MuJoCo, the state is not reset: not a divergence
    assert stepper.step() is None


def test_result_before_the_end_is_not_a_success():
    sim = episode_mod.EpisodeSim(EpisodeConfig(scenario="stand", object=None, duration_s=1.0))
    for _ in range(10):
        assert not sim.physics_step()
    r = sim.result()
    assert r.fell and r.failure_reason == "incomplete: stopped at t=0.05 s of 1 s"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scenario": "dance"}, "unknown scenario 'dance'"),
        ({"object": "piano"}, "unknown object 'piano'"),
        ({"duration_s": -1.0}, "duration must be > 0"),
        ({"seed": "abc"}, "seed must be an integer"),
        ({"scenario": "walk", "object": "box"}, "walk scenario has no object"),
        ({"scenario": "straight", "walk_ranges": WalkCommandRanges()}, "only with a walk scenario"),
        ({"scenario": "walk", "object": None, "walk_ranges": {"vx_mps": (0, 1)}}, "walk_ranges must be None or a"),
    ],
)
def test_bad_config_is_rejected_with_a_clear_message(kwargs, message):
    with pytest.raises(ValueError, match=message):
        EpisodeConfig(**kwargs)


def test_walk_ranges_of_zero_width_hold_one_command_after_settling():
    held = WalkCommandRanges(vx_mps=(0.3, 0.3), vy_mps=(0.0, 0.0), wz_radps=(0.2, 0.2), root_height_m=(0.7, 0.7))
    sim = episode_mod.EpisodeSim(EpisodeConfig(scenario="walk", object=None, duration_s=8.0, walk_ranges=held))
    assert sim.schedule.command(0.0).vx_mps == 0.0  # standing while settling
    c = sim.schedule.command(7.9)  # reached through the command rate limits, then held
    assert (c.vx_mps, c.vy_mps, c.wz_radps, c.root_height_m) == pytest.approx((0.3, 0.0, 0.2, 0.7))
    default = episode_mod.EpisodeSim(EpisodeConfig(scenario="walk", object=None, duration_s=8.0))
    assert default.schedule.command(7.9).vx_mps != pytest.approx(0.3)  # the suite's random draw


def test_registry_names_the_choices_and_the_episode_needs_a_built_learned_controller():
    with pytest.raises(ValueError, match="unknown controller 'mpc'; choose from wbc, locomotion"):
        registry.make_controller("mpc")
    with pytest.raises(ValueError, match="controller 'wbc' runs no policy: a policy file is for teacher"):
        registry.make_controller("wbc", "p.pt")
    assert registry.is_learned("student") and not registry.is_learned("admittance")
    with pytest.raises(ValueError, match="controller 'student': pass the built controller"):
        episode_mod.EpisodeSim(EpisodeConfig(controller="student", scenario="stand", object=None, duration_s=1.0))


@pytest.mark.parametrize("cone, impratio, creeps", [("elliptic", 100.0, False), ("pyramidal", 1.0, True)])
def test_stance_feet_hold_under_a_steady_push_without_creeping(cone, impratio, creeps):
    """A standing robot leaning into a 15 N torso push: with the default contact options its feet
    stay within 0.5 mm over 1.5 s; MuJoCo's own defaults let them creep by over 1 mm (~1.4 mm/s)."""
    cfg = EpisodeConfig(controller="wbc", scenario="stand", object=None, seed=0, duration_s=3.0, suite="push", state="true",
                        scene=SceneConfig(object_name=None, friction_cone=cone, impratio=impratio),
                        disturbance=ForceDisturbance(target="torso", end_N=15.0, ramp_start_s=1.0, ramp_duration_s=0.5))
    sim = episode_mod.EpisodeSim(cfg)
    feet = sim.sensors.foot_bodies
    start_m = None
    while not sim.physics_step():
        if sim.step_index == int(round(1.5 / sim.scene.model.opt.timestep)):  # push at full force from here
            start_m = {s: sim.scene.data.xpos[b][:2].copy() for s, b in feet.items()}
    assert sim.reason is None and start_m is not None
    creep_m = max(float(np.linalg.norm(sim.scene.data.xpos[b][:2] - start_m[s])) for s, b in feet.items())
    if creeps:
        assert creep_m > 1e-3
    else:
        assert creep_m < 5e-4
