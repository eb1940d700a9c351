"""What reaches the controllers with `state="estimated"`: the sensor readings and the estimator's
output on them, nothing else of the simulator's state (for every registered controller)."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola import registry
from hybrid_cola.controllers.estimation.state_estimator import StateEstimator
from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim
from hybrid_cola.sim.state_source import EstimatedStateSource, TrueStateSource

TICKS = 12


def _spied_episode(controller_name: str, state: str = "estimated"):
    """A short collab-like episode whose readings, observations and WBC inputs are recorded per tick."""
    cfg = EpisodeConfig(controller=controller_name, scenario="straight", object="box", seed=3, duration_s=1.0, state=state)
    sim = EpisodeSim(cfg, registry.make_controller(controller_name))
    seen = {"readings": [], "obs": [], "state": [], "truth": [], "planned": [], "tick_t": []}
    source = sim.state_source
    if isinstance(source, EstimatedStateSource):
        read = source.readings

        def readings(t_s):
            r = read(t_s)
            if not seen["readings"] or seen["readings"][-1][0] != t_s:
                seen["readings"].append((t_s, r))
            return r
        source.readings = readings
    act, step = sim.controller.act, sim.wbc.step

    def spy_act(obs):
        d = sim.scene.data
        seen["truth"].append((d.qpos.copy(), d.qvel.copy(), sim.sensors.foot_forces_N()))
        targets = sim.wbc.last_targets
        seen["planned"].append(None if targets is None else {"left": targets.support_left, "right": targets.support_right})
        seen["obs"].append(obs)
        seen["tick_t"].append(sim.t_s)
        return act(obs)

    def spy_step(state, *args, **kwargs):
        seen["state"].append(state)
        return step(state, *args, **kwargs)
    sim.controller.act, sim.wbc.step = spy_act, spy_step
    for _ in range(TICKS * sim.decimation):
        sim.physics_step()
    assert sim.reason is None
    return sim, seen


@pytest.mark.parametrize("controller_name", sorted(registry.available_controllers()))
def test_controllers_see_only_the_readings_and_their_estimate(controller_name):
    sim, seen = _spied_episode(controller_name)
    assert len(seen["obs"]) == TICKS == len(seen["state"])
    tick_readings = {t: r for t, r in seen["readings"]}  # by the time they were read at (their t_s lags it)
    replay = StateEstimator(sim.state_source.estimator.cfg, model=sim.state_source.estimator.model)
    replay.reset(tick_readings[0.0], seen["truth"][0][0][0:3])  # the known start pose
    for obs, state, truth, planned, t_s in zip(seen["obs"], seen["state"], seen["truth"], seen["planned"], seen["tick_t"]):
        p = obs.proprio
        r = tick_readings[t_s]
        assert p.t_s == r.t_s
        est = replay.update(r, planned)  # the same estimate again, from the readings alone
        # the controller's observation: the readings, and the estimate of the pelvis
        for name, value in (("joint_pos_rad", r.joint_pos_rad), ("joint_vel_radps", r.joint_vel_radps),
                            ("joint_torque_applied_Nm", r.joint_torque_applied_Nm),
                            ("gyro_root_radps", r.imu.gyro_imu_radps), ("quat_world_root_wxyz", r.imu.quat_world_imu_wxyz),
                            ("base_pos_world_m", est.p_world_base_m), ("base_lin_vel_world_mps", est.v_world_base_mps)):
            np.testing.assert_array_equal(getattr(p, name), value, err_msg=name)
        # the WBC's input: the same, and the estimated foot forces (not MuJoCo's contacts)
        q_est, v_est = est.pin_state(r.joint_pos_rad, r.joint_vel_radps)
        np.testing.assert_array_equal(state.q_pin, q_est)
        np.testing.assert_array_equal(state.v_pin, v_est)
        assert state.foot_force_N == est.foot_force_N
        qpos, qvel, forces = truth
        assert not np.array_equal(p.joint_pos_rad, qpos[7:36])  # noisy: not the simulator's angles
        if t_s > 0.0:
            assert state.foot_force_N != forces
        # wrist F/T and privileged state only for the controllers that declare them
        assert (obs.wrist_ft is not None) == sim.controller.needs_wrist_ft
        assert (obs.privileged is not None) == sim.controller.needs_privileged


def test_the_true_state_source_gives_the_simulator_state():
    sim, seen = _spied_episode("admittance", state="true")
    assert isinstance(sim.state_source, TrueStateSource)
    for obs, state, truth in zip(seen["obs"], seen["state"], seen["truth"]):
        qpos, qvel, forces = truth
        np.testing.assert_array_equal(obs.proprio.base_pos_world_m, qpos[0:3])
        np.testing.assert_array_equal(obs.proprio.joint_pos_rad, qpos[7:36])
        np.testing.assert_array_equal(state.q_pin[:3], qpos[0:3])
        assert state.foot_force_N == forces


def test_an_estimated_walk_reports_the_estimator_errors():
    cfg = EpisodeConfig(controller="wbc", scenario="walk", object=None, seed=1, duration_s=3.0, suite="walk")
    result = EpisodeSim(cfg).run()
    m = result.metrics
    assert not result.fell
    assert 0.0 < m["est_vel_rms_mps"] < 0.05  # the target, on a short walk
    assert 0.0 <= m["contact_mismatch"] < 0.1
    assert m["touchdown_delay_s"] is not None and abs(m["touchdown_delay_s"]) <= 0.02
