"""The sensor models of `sim.sensor_noise`: noise levels, biases, quantisation, yaw drift, delay."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hybrid_cola.controllers.estimation.readings import ImuReading, SensorReadings
from hybrid_cola.robots.g1 import NUM_JOINTS
from hybrid_cola.sim.sensor_noise import (
    JOINT_POS_RESOLUTION_14BIT_RAD,
    NOISELESS,
    SensorDelay,
    SensorNoise,
    SensorNoiseConfig,
    _perturbed_quat,
)

IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0])


def only(**kwargs) -> SensorNoiseConfig:
    """NOISELESS with the given fields set."""
    return dataclasses.replace(NOISELESS, **kwargs)


def reading(t_s: float, seed: int = 0, quat_wxyz: np.ndarray | None = None) -> SensorReadings:
    """A reading of random values at t_s (unit quaternion, 29 joints)."""
    rng = np.random.default_rng(seed)
    if quat_wxyz is None:
        quat_wxyz = rng.standard_normal(4)
        quat_wxyz /= np.linalg.norm(quat_wxyz)
    return SensorReadings(
        t_s=t_s,
        imu=ImuReading(quat_world_imu_wxyz=np.array(quat_wxyz, dtype=np.float64),
                       gyro_imu_radps=rng.standard_normal(3), accel_imu_mps2=rng.standard_normal(3) + [0, 0, 9.81]),
        joint_pos_rad=rng.uniform(-2.0, 2.0, NUM_JOINTS), joint_vel_radps=rng.standard_normal(NUM_JOINTS),
        joint_torque_applied_Nm=10.0 * rng.standard_normal(NUM_JOINTS))


def arrays(r: SensorReadings) -> list[np.ndarray]:
    return [r.imu.quat_world_imu_wxyz, r.imu.gyro_imu_radps, r.imu.accel_imu_mps2, r.joint_pos_rad,
            r.joint_vel_radps, r.joint_torque_applied_Nm]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


# --- configuration ---------------------------------------------------------------------------

def test_defaults_are_the_documented_values():
    cfg = SensorNoiseConfig()
    assert (cfg.gyro_noise_radps, cfg.gyro_bias_radps, cfg.accel_noise_mps2, cfg.accel_bias_mps2) == (0.004, 0.003, 0.03, 0.03)
    assert (cfg.imu_tilt_noise_rad, cfg.imu_yaw_drift_radps_per_sqrt_s) == (0.005, 0.001)
    assert cfg.joint_pos_resolution_rad == JOINT_POS_RESOLUTION_14BIT_RAD == pytest.approx(3.835e-4, rel=1e-3)
    assert (cfg.joint_pos_noise_rad, cfg.joint_vel_noise_radps, cfg.joint_torque_noise_Nm) == (1e-4, 0.015, 0.2)
    assert cfg.latency_steps == 1 and cfg.latency_s == 0.005
    assert not cfg.is_noiseless


def test_noiseless_is_all_zeros_and_reachable_from_the_class():
    assert SensorNoiseConfig.NOISELESS is NOISELESS
    assert all(getattr(NOISELESS, f.name) == 0 for f in dataclasses.fields(SensorNoiseConfig))
    assert NOISELESS.is_noiseless and only(latency_steps=3).is_noiseless
    assert not only(joint_pos_resolution_rad=0.01).is_noiseless


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(SensorNoiseConfig) if f.name != "latency_steps"])
@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, "0.1", True])
def test_a_bad_float_field_is_named(name, bad):
    with pytest.raises(ValueError, match=rf"SensorNoiseConfig\.{name} must be a finite number >= 0"):
        SensorNoiseConfig(**{name: bad})


@pytest.mark.parametrize("bad", [-1, 1.0, 1.5, True, math.nan])
def test_a_bad_latency_is_named(bad):
    with pytest.raises(ValueError, match=r"SensorNoiseConfig\.latency_steps must be an integer >= 0"):
        SensorNoiseConfig(latency_steps=bad)
    with pytest.raises(ValueError, match="latency_steps"):
        SensorDelay(bad)


# --- SensorNoise -----------------------------------------------------------------------------

def test_noiseless_returns_bit_equal_copies_and_leaves_the_input_alone():
    noise = SensorNoise(NOISELESS, seed=1)
    for k in range(3):
        true = reading(0.01 * k, seed=k)
        before = [a.copy() for a in arrays(true)]
        out = noise.corrupt(true)
        assert out.t_s == true.t_s
        for o, t, b in zip(arrays(out), arrays(true), before):
            assert o.dtype == np.float64 and o.tobytes() == t.tobytes() == b.tobytes()
            assert not np.shares_memory(o, t)


def test_corrupt_does_not_modify_its_input():
    true = reading(0.0)
    before = [a.copy() for a in arrays(true)]
    out = SensorNoise(SensorNoiseConfig(), seed=2).corrupt(true)
    assert all(np.array_equal(a, b) for a, b in zip(arrays(true), before))
    assert all(not np.array_equal(o, t) for o, t in zip(arrays(out), arrays(true)))


def test_same_seed_same_sequence_other_seed_other_sequence():
    cfg = SensorNoiseConfig()
    a, b, c = SensorNoise(cfg, seed=7), SensorNoise(cfg, seed=7), SensorNoise(cfg, seed=8)
    for k in range(5):
        true = reading(0.01 * k, seed=k)
        np.random.seed(k)  # numpy's global state plays no part
        ra, rb, rc = a.corrupt(true), b.corrupt(true), c.corrupt(true)
        assert all(np.array_equal(x, y) for x, y in zip(arrays(ra), arrays(rb)))
        assert all(not np.array_equal(x, y) for x, y in zip(arrays(ra)[1:], arrays(rc)[1:]))


def test_white_noise_std_matches_the_config():
    cfg = only(gyro_noise_radps=0.004, accel_noise_mps2=0.03, joint_vel_noise_radps=0.015, joint_torque_noise_Nm=0.2,
               joint_pos_noise_rad=1e-4)
    noise = SensorNoise(cfg, seed=3)
    true = reading(0.0)
    errs: dict[str, list[np.ndarray]] = {"gyro": [], "accel": [], "pos": [], "vel": [], "tau": []}
    for k in range(2000):
        out = noise.corrupt(dataclasses.replace(true, t_s=0.01 * k))
        errs["gyro"].append(out.imu.gyro_imu_radps - true.imu.gyro_imu_radps)
        errs["accel"].append(out.imu.accel_imu_mps2 - true.imu.accel_imu_mps2)
        errs["pos"].append(out.joint_pos_rad - true.joint_pos_rad)
        errs["vel"].append(out.joint_vel_radps - true.joint_vel_radps)
        errs["tau"].append(out.joint_torque_applied_Nm - true.joint_torque_applied_Nm)
    for key, std in (("gyro", 0.004), ("accel", 0.03), ("pos", 1e-4), ("vel", 0.015), ("tau", 0.2)):
        e = np.array(errs[key])
        assert np.std(e) == pytest.approx(std, rel=0.1), key
        assert abs(np.mean(e)) < 0.1 * std, key  # no bias configured
        assert np.all(np.abs(np.std(e, axis=0) / std - 1.0) < 0.1), key  # every axis / joint


def test_bias_is_constant_within_an_episode_and_drawn_per_episode():
    cfg = only(gyro_bias_radps=0.003, accel_bias_mps2=0.03)
    noise = SensorNoise(cfg, seed=4)
    offsets = []
    for k in range(20):
        true = reading(0.01 * k, seed=k)
        out = noise.corrupt(true)
        offsets.append(np.concatenate([out.imu.gyro_imu_radps - true.imu.gyro_imu_radps,
                                       out.imu.accel_imu_mps2 - true.imu.accel_imu_mps2]))
        assert np.array_equal(out.joint_vel_radps, true.joint_vel_radps)
    offsets = np.array(offsets)
    np.testing.assert_allclose(offsets, np.broadcast_to(offsets[0], offsets.shape), atol=1e-12)
    np.testing.assert_allclose(offsets[0], np.concatenate([noise.gyro_bias_radps, noise.accel_bias_mps2]), atol=1e-12)
    # over episodes, the bias is a zero-mean draw with the configured std
    episodes = [SensorNoise(cfg, seed=s) for s in range(500)]
    biases = np.array([np.concatenate([n.gyro_bias_radps / 0.003, n.accel_bias_mps2 / 0.03]) for n in episodes])
    assert np.std(biases) == pytest.approx(1.0, rel=0.1)
    assert abs(np.mean(biases)) < 0.1


def test_joint_positions_are_rounded_to_the_nearest_step():
    step = 0.1
    noise = SensorNoise(only(joint_pos_resolution_rad=step), seed=5)
    true = reading(0.0)
    pos = np.zeros(NUM_JOINTS)
    pos[:5] = [0.26, -0.04, 0.149, -0.151, 1.0]
    out = noise.corrupt(dataclasses.replace(true, joint_pos_rad=pos))
    np.testing.assert_allclose(out.joint_pos_rad[:5], [0.3, 0.0, 0.1, -0.2, 1.0], atol=1e-15)
    assert np.array_equal(out.joint_vel_radps, true.joint_vel_radps)

    fine = SensorNoise(only(joint_pos_resolution_rad=JOINT_POS_RESOLUTION_14BIT_RAD), seed=5).corrupt(true)
    ticks = fine.joint_pos_rad / JOINT_POS_RESOLUTION_14BIT_RAD
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-9)
    assert np.all(np.abs(fine.joint_pos_rad - true.joint_pos_rad) <= 0.5 * JOINT_POS_RESOLUTION_14BIT_RAD + 1e-15)


def test_perturbed_quat_by_hand():
    theta = 0.2
    np.testing.assert_allclose(_perturbed_quat(IDENTITY_WXYZ, theta, 0.0, 0.0),
                               [math.cos(theta / 2), math.sin(theta / 2), 0, 0], atol=1e-15)
    np.testing.assert_allclose(_perturbed_quat(IDENTITY_WXYZ, 0.0, 0.0, theta),
                               [math.cos(theta / 2), 0, 0, math.sin(theta / 2)], atol=1e-15)
    # yaw applied after the tilt, both in the world frame: q_yaw * q_tilt * q
    q = np.array([0.5, 0.5, -0.5, 0.5])
    q_tilt = np.array([math.cos(0.05), 0.0, math.sin(0.05), 0.0])  # 0.1 rad about world y
    q_yaw = np.array([math.cos(0.3), 0.0, 0.0, math.sin(0.3)])  # 0.6 rad about world z
    expected = quat_mul(quat_mul(q_yaw, q_tilt), q)
    np.testing.assert_allclose(_perturbed_quat(q, 0.0, 0.1, 0.6), expected * np.sign(expected[0]), atol=1e-15)
    # a negative-w input comes back with w >= 0, the same rotation
    np.testing.assert_allclose(_perturbed_quat(-q, 0.0, 0.0, 0.0), q, atol=1e-15)


def test_tilt_noise_keeps_a_unit_quaternion_and_tilts_only():
    sigma = 0.005
    noise = SensorNoise(only(imu_tilt_noise_rad=sigma), seed=6)
    tilts = []
    for k in range(2000):
        true = reading(0.01 * k, seed=k)
        q_true = true.imu.quat_world_imu_wxyz
        q = noise.corrupt(true).imu.quat_world_imu_wxyz
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[0] >= 0.0
        q_err = quat_mul(q, conj(q_true))  # world-frame error rotation
        q_err *= np.sign(q_err[0])
        assert abs(q_err[3]) < 1e-12  # no rotation about world z
        tilts.append(2.0 * q_err[1:3])  # small angle: rotation vector = 2 * vector part
    assert np.std(tilts) == pytest.approx(sigma, rel=0.1)


def test_yaw_drift_is_a_random_walk_in_sqrt_t():
    rate = 0.01  # rad / sqrt(s)
    cfg = only(imu_yaw_drift_radps_per_sqrt_s=rate)
    at_1s, at_4s = [], []
    for seed in range(300):
        noise = SensorNoise(cfg, seed=seed)
        for k in range(41):  # t = 0 .. 4 s by 0.1 s
            t_s = 0.1 * k
            q = noise.corrupt(reading(t_s, quat_wxyz=IDENTITY_WXYZ)).imu.quat_world_imu_wxyz
            yaw_rad = 2.0 * math.atan2(q[3], q[0])
            assert yaw_rad == pytest.approx(noise.yaw_drift_rad, abs=1e-12) and q[1] == q[2] == 0.0
            if k == 10:
                at_1s.append(yaw_rad)
            elif k == 40:
                at_4s.append(yaw_rad)
    std_1s, std_4s = np.std(at_1s), np.std(at_4s)
    assert std_1s == pytest.approx(rate * 1.0, rel=0.2)
    assert std_4s == pytest.approx(rate * 2.0, rel=0.2)
    assert 1.5 < std_4s / std_1s < 2.5


def test_the_first_call_adds_no_drift_and_time_must_not_go_back():
    noise = SensorNoise(only(imu_yaw_drift_radps_per_sqrt_s=1.0), seed=0)
    noise.corrupt(reading(5.0, quat_wxyz=IDENTITY_WXYZ))
    assert noise.yaw_drift_rad == 0.0
    noise.corrupt(reading(5.0, quat_wxyz=IDENTITY_WXYZ))  # the same time: dt 0
    assert noise.yaw_drift_rad == 0.0
    with pytest.raises(ValueError, match="t_s must not decrease"):
        noise.corrupt(reading(4.99))


def test_a_non_integer_seed_is_refused():
    with pytest.raises(ValueError, match="seed"):
        SensorNoise(SensorNoiseConfig(), seed=1.5)


# --- SensorDelay -----------------------------------------------------------------------------

def test_delay_of_two_returns_the_reading_of_two_pushes_ago():
    delay = SensorDelay(2)
    rs = [reading(0.005 * k, seed=k) for k in range(6)]
    out = [delay.push(r) for r in rs]
    assert [o is r for o, r in zip(out, [rs[0], rs[0], rs[0], rs[1], rs[2], rs[3]])] == [True] * 6
    delay.reset()
    assert delay.push(rs[5]) is rs[5]


def test_delay_zero_returns_its_input():
    delay = SensorDelay(0)
    rs = [reading(0.005 * k, seed=k) for k in range(3)]
    assert all(delay.push(r) is r for r in rs)


def test_tilt_error_is_a_gauss_markov_process_of_the_given_std_and_correlation_time():
    sigma, tau_s, dt_s = 0.005, 2.0, 0.01
    noise = SensorNoise(only(imu_tilt_noise_rad=sigma, imu_tilt_correlation_s=tau_s), seed=11)
    tilts = []
    for k in range(40000):  # 400 s = 200 correlation times
        noise.corrupt(reading(dt_s * k, seed=0))
        tilts.append(noise.tilt_rad.copy())
    tilts = np.array(tilts)
    assert np.std(tilts, axis=0) == pytest.approx([sigma, sigma], rel=0.15)
    lag = int(tau_s / dt_s)  # the autocorrelation after one correlation time: exp(-1)
    for axis in range(2):
        x = tilts[:, axis]
        assert np.corrcoef(x[:-lag], x[lag:])[0, 1] == pytest.approx(np.exp(-1.0), abs=0.08)
        assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(np.exp(-dt_s / tau_s), abs=0.01)
