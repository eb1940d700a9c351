"""The pelvis Kalman filter of `controllers.estimation.base_kf` on synthetic motions with known answers.

The measurements are simulated here: feet fixed in the world (or a swinging foot on a known path),
the pelvis moving; a foot's kinematics are r_base_foot = R^T (p_foot - p) and v_base_foot =
R^T (v_foot - v) (the foot's velocity relative to the pelvis origin, pelvis axes), as the module
docstring defines them.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_cola.controllers.estimation.base_kf import BaseKFConfig, BaseStateKF
from hybrid_cola.robots.g1 import SIDES

DT_S = 0.01  # 100 Hz
FEET_WORLD_M = {"left": np.array([0.05, 0.12, 0.0]), "right": np.array([0.05, -0.12, 0.0])}
BOTH_DOWN = {"left": 1.0, "right": 1.0}


def rot_z(yaw_rad: float) -> np.ndarray:
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(roll_rad: float) -> np.ndarray:
    c, s = np.cos(roll_rad), np.sin(roll_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def kinematics(R: np.ndarray, p: np.ndarray, v: np.ndarray, feet: dict[str, np.ndarray],
               feet_vel: dict[str, np.ndarray] | None = None) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The feet's (r_base_foot, v_base_foot), pelvis axes, of a pelvis at p, v (3,) with orientation R."""
    feet_vel = feet_vel or {s: np.zeros(3) for s in SIDES}
    r = {s: R.T @ (feet[s] - p) for s in SIDES}
    vel = {s: R.T @ (feet_vel[s] - v) for s in SIDES}
    return r, vel


def started(p: np.ndarray, v: np.ndarray, feet: dict[str, np.ndarray] = FEET_WORLD_M,
            cfg: BaseKFConfig = BaseKFConfig()) -> BaseStateKF:
    kf = BaseStateKF(cfg)
    kf.reset(p.copy(), v.copy(), {s: feet[s].copy() for s in SIDES})
    return kf


def test_predict_integrates_exactly_hand_computed():
    # p += v dt + a dt^2 / 2, v += a dt, feet unchanged; dt = 0.1:
    # p = [1 + 0.05 + 0.01, 2 - 0.1, 3 - 0.02], v = [0.5 + 0.2, -1, -0.4]
    kf = started(np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 0.0]))
    kf.predict(np.array([2.0, 0.0, -4.0]), 0.1, BOTH_DOWN)
    np.testing.assert_allclose(kf.p_world_base_m, [1.06, 1.9, 2.98], rtol=0, atol=1e-12)
    np.testing.assert_allclose(kf.v_world_base_mps, [0.7, -1.0, -0.4], rtol=0, atol=1e-12)
    for s in SIDES:
        np.testing.assert_array_equal(kf.p_world_foot_m(s), FEET_WORLD_M[s])


def test_predict_covariance_hand_computed():
    # P = F P0 F^T + Q with F = [[I, dt I], [0, I]] on (p, v); P0 = diag(sp^2, sv^2, sf^2):
    # P_pp = sp^2 + dt^2 sv^2 + q_p, P_pv = dt sv^2, P_vv = sv^2 + (sa dt)^2,
    # foot: sf^2 + (1 + (1 - trust) k) q_f
    cfg = BaseKFConfig(accel_noise_mps2=0.5, base_pos_noise_m=0.01, foot_noise_m=0.02, swing_noise_factor=3.0)
    kf = BaseStateKF(cfg)
    kf.reset(np.zeros(3), np.zeros(3), {s: np.zeros(3) for s in SIDES}, std_pos_m=0.1, std_vel_mps=0.2)
    dt = 0.1
    kf.predict(np.zeros(3), dt, {"left": 1.0, "right": 0.0})
    P = kf.P
    np.testing.assert_allclose(np.diag(P)[0:3], 0.01 + 0.01 * 0.04 + 1e-4, rtol=1e-12)
    np.testing.assert_allclose(np.diag(P)[3:6], 0.04 + 0.05 ** 2, rtol=1e-12)
    np.testing.assert_allclose(np.diag(P[0:3, 3:6]), 0.1 * 0.04, rtol=1e-12)
    np.testing.assert_allclose(np.diag(P[3:6, 0:3]), 0.1 * 0.04, rtol=1e-12)
    np.testing.assert_allclose(np.diag(P)[6:9], 0.01 + 4e-4, rtol=1e-12)  # left: trust 1
    np.testing.assert_allclose(np.diag(P)[9:12], 0.01 + 4.0 * 4e-4, rtol=1e-12)  # right: trust 0, 1 + 3
    off = P.copy()
    off[np.diag_indices(12)] = 0.0
    off[0:3, 3:6][np.diag_indices(3)] = 0.0
    off[3:6, 0:3][np.diag_indices(3)] = 0.0
    np.testing.assert_array_equal(off, 0.0)  # nothing else couples


def test_reset_sets_state_and_covariance():
    kf = BaseStateKF()
    kf.x[:] = 7.0
    feet = {"left": np.array([1.0, 2.0, 3.0]), "right": np.array([4.0, 5.0, 6.0])}
    kf.reset(np.array([0.1, 0.2, 0.3]), np.array([-0.4, 0.5, -0.6]), feet, std_pos_m=0.01, std_vel_mps=0.2)
    np.testing.assert_array_equal(kf.p_world_base_m, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(kf.v_world_base_mps, [-0.4, 0.5, -0.6])
    np.testing.assert_array_equal(kf.p_world_foot_m("left"), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(kf.p_world_foot_m("right"), [4.0, 5.0, 6.0])
    np.testing.assert_allclose(kf.P, np.diag([1e-4] * 3 + [0.04] * 3 + [1e-4] * 6), rtol=1e-12)
    with_bias = BaseStateKF(BaseKFConfig(accel_bias_init_mps2=0.05))
    with_bias.x[:] = 7.0
    with_bias.reset(np.zeros(3), np.zeros(3), feet, std_pos_m=0.01, std_vel_mps=0.2)
    np.testing.assert_array_equal(with_bias.accel_bias_world_mps2, 0.0)
    np.testing.assert_allclose(with_bias.P, np.diag([1e-4] * 3 + [0.04] * 3 + [1e-4] * 6 + [0.0025] * 3), rtol=1e-12)
    # the accessors give copies
    kf.p_world_base_m[0] = 99.0
    assert kf.x[0] == 0.1


def test_correct_with_uninformed_velocity_averages_the_stance_feet():
    # A vague velocity prior (std 1e3) and consistent positions: v becomes the mean of the two feet's
    # zero-velocity measurements -R v_base_foot (equal noises); a swinging foot's (trust 0) is ignored.
    R = rot_z(np.pi / 2)
    p = np.array([0.0, 0.0, 0.75])
    r, _ = kinematics(R, p, np.zeros(3), FEET_WORLD_M)
    vel = {"left": R.T @ -np.array([0.4, 0.0, 0.0]), "right": R.T @ -np.array([0.6, 0.0, 0.0])}
    kf = BaseStateKF()
    kf.reset(p, np.zeros(3), FEET_WORLD_M, std_vel_mps=1e3)
    kf.correct(R, r, vel, BOTH_DOWN)
    np.testing.assert_allclose(kf.v_world_base_mps, [0.5, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(kf.p_world_base_m, p, atol=1e-12)  # no position innovation

    kf.reset(p, np.zeros(3), FEET_WORLD_M, std_vel_mps=1e3)
    kf.correct(R, r, vel, {"left": 0.0, "right": 1.0})
    # left's velocity noise is 1 + swing_noise_factor times larger: v = 0.6 - 0.2 / (2 + factor) to 1e-6
    factor = kf.cfg.swing_noise_factor
    np.testing.assert_allclose(kf.v_world_base_mps, [0.6 - 0.2 / (2.0 + factor), 0.0, 0.0], atol=1e-6)


def test_extra_velocity_noise_weights_the_feet_by_inverse_variance():
    # the same two stance feet, the left's zero-velocity std raised from 0.02 to sqrt(0.02^2 + 0.06^2)
    # (a rolling foot): v is the inverse-variance mean 0.4 w + 0.6 (1 - w), w = 1 / (1 + 10)
    R = rot_z(0.3)
    p = np.array([0.0, 0.0, 0.75])
    r, _ = kinematics(R, p, np.zeros(3), FEET_WORLD_M)
    vel = {"left": R.T @ -np.array([0.4, 0.0, 0.0]), "right": R.T @ -np.array([0.6, 0.0, 0.0])}
    kf = BaseStateKF(BaseKFConfig(kin_vel_noise_mps=0.02))
    kf.reset(p, np.zeros(3), FEET_WORLD_M, std_vel_mps=1e3)
    kf.correct(R, r, vel, BOTH_DOWN, {"left": 0.06, "right": 0.0})
    w = 1.0 / (1.0 + 10.0)
    np.testing.assert_allclose(kf.v_world_base_mps, [0.4 * w + 0.6 * (1.0 - w), 0.0, 0.0], atol=1e-6)


def test_consistent_measurements_leave_a_correct_state_unchanged():
    # truth = estimate and kinematics consistent: zero innovation, the state follows the truth exactly
    R = rot_z(0.7) @ rot_x(0.1)
    p, v = np.array([0.2, -0.1, 0.75]), np.array([0.5, -0.2, 0.0])
    kf = started(p, v)
    for _ in range(50):
        p = p + v * DT_S
        kf.predict(np.zeros(3), DT_S, BOTH_DOWN)
        kf.correct(R, *kinematics(R, p, v, FEET_WORLD_M), BOTH_DOWN)
    np.testing.assert_allclose(kf.p_world_base_m, p, atol=1e-12)
    np.testing.assert_allclose(kf.v_world_base_mps, v, atol=1e-12)


def run_constant_velocity(v_true: np.ndarray, R: np.ndarray, duration_s: float = 1.0) -> tuple[BaseStateKF, np.ndarray, list[float]]:
    """The filter started at v = 0 on a pelvis moving at v_true with both feet planted; returns
    (filter, true final position, |v error| per tick)."""
    p = np.array([0.0, 0.0, 0.75])
    kf = started(p, np.zeros(3))
    errors = []
    for _ in range(round(duration_s / DT_S)):
        p = p + v_true * DT_S
        kf.predict(np.zeros(3), DT_S, BOTH_DOWN)  # gravity-compensated accelerometer at constant velocity
        kf.correct(R, *kinematics(R, p, v_true, FEET_WORLD_M), BOTH_DOWN)
        errors.append(float(np.linalg.norm(kf.v_world_base_mps - v_true)))
    return kf, p, errors


def test_constant_velocity_converges_from_zero():
    # truth 0.5 m/s forward of a pelvis yawed 30 deg; the filter starts at rest. Measured: 0.13 m/s
    # error after 0.2 s, 6.7e-3 after 0.5 s, an overshoot of 1.8e-3 at 0.75 s, 8.4e-4 after 1 s.
    v_true = np.array([0.5 * np.cos(np.pi / 6), 0.5 * np.sin(np.pi / 6), 0.0])
    kf, p, errors = run_constant_velocity(v_true, rot_z(np.pi / 6))
    assert errors[-1] < 0.003
    assert errors[49] < 0.02
    assert max(errors[60:]) < 0.003  # settled after 0.6 s: the overshoot stays within a few mm/s
    # the absolute position is odometry, but the feet relative to the pelvis are measured: a few mm
    for s in SIDES:
        rel_est = kf.p_world_foot_m(s) - kf.p_world_base_m
        np.testing.assert_allclose(rel_est, FEET_WORLD_M[s] - p, atol=2e-3)
    assert np.linalg.norm(kf.p_world_base_m - p) < 0.01


def test_known_acceleration_profile_is_tracked():
    # a(t) = A sin(w t) d, v(t) = A/w (1 - cos w t) d, p(t) = p0 + (A/w t - A/w^2 sin w t) d, on a pelvis
    # that also rolls and yaws; the accel input is the step's mean acceleration (v(t1) - v(t0)) / dt.
    # Measured: max |v error| 6.3e-5 m/s, max |p error| 1.1e-5 m; ignoring the accelerometer: 0.34 m/s.
    A_mps2, w_radps = 2.0, 2.0 * np.pi
    d = np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1.0, 0.5, 0.2])
    p0 = np.array([0.2, -0.1, 0.75])

    def vel(t: float) -> np.ndarray:
        return A_mps2 / w_radps * (1.0 - np.cos(w_radps * t)) * d

    def pos(t: float) -> np.ndarray:
        return p0 + (A_mps2 / w_radps * t - A_mps2 / w_radps ** 2 * np.sin(w_radps * t)) * d

    def track(accel_gain: float) -> tuple[float, float]:
        kf = started(p0, np.zeros(3))
        v_err, p_err = 0.0, 0.0
        for k in range(200):
            t0, t1 = k * DT_S, (k + 1) * DT_S
            a = (vel(t1) - vel(t0)) / DT_S
            R = rot_z(0.3 * np.sin(t1)) @ rot_x(0.1 * np.sin(3.0 * t1))
            kf.predict(accel_gain * a, DT_S, BOTH_DOWN)
            kf.correct(R, *kinematics(R, pos(t1), vel(t1), FEET_WORLD_M), BOTH_DOWN)
            v_err = max(v_err, float(np.linalg.norm(kf.v_world_base_mps - vel(t1))))
            p_err = max(p_err, float(np.linalg.norm(kf.p_world_base_m - pos(t1))))
        return v_err, p_err

    v_err, p_err = track(1.0)
    assert v_err < 1e-3
    assert p_err < 2e-4
    assert track(0.0)[0] > 0.1  # the accelerometer carries the motion: without it the lag is large
    assert track(-1.0)[0] > 0.3  # a sign error in the acceleration


def run_stance_switch(left_trust_in_swing: float) -> dict[str, float]:
    """Walk at 0.3 m/s: both feet down 0.3 s, the left swings 0.4 s (0.3 m forward, 0.1 m up; its
    kinematic velocity is its true relative velocity), lands, 0.8 s double support. Returns the max
    errors per phase."""
    v = np.array([0.3, 0.0, 0.0])
    p = np.array([0.0, 0.0, 0.75])
    kf = started(p, v)
    start, land = FEET_WORLD_M["left"].copy(), FEET_WORLD_M["left"] + np.array([0.3, 0.0, 0.0])
    out = {"base_pos": 0.0, "base_vel": 0.0, "swing_foot": 0.0, "landed_foot": 0.0, "stance_foot": 0.0}
    R = np.eye(3)
    for k in range(150):
        p = p + v * DT_S
        if 30 <= k < 70:
            s = (k + 1 - 30) / 40
            left = start + (land - start) * s + np.array([0.0, 0.0, 0.1 * np.sin(np.pi * s)])
            left_vel = (land - start) / 0.4 + np.array([0.0, 0.0, 0.1 * np.pi / 0.4 * np.cos(np.pi * s)])
            trust = {"left": left_trust_in_swing, "right": 1.0}
        else:
            left, left_vel, trust = (start if k < 30 else land), np.zeros(3), BOTH_DOWN
        feet = {"left": left, "right": FEET_WORLD_M["right"]}
        kf.predict(np.zeros(3), DT_S, trust)
        kf.correct(R, *kinematics(R, p, v, feet, {"left": left_vel, "right": np.zeros(3)}), trust)
        out["base_pos"] = max(out["base_pos"], float(np.linalg.norm(kf.p_world_base_m - p)))
        out["base_vel"] = max(out["base_vel"], float(np.linalg.norm(kf.v_world_base_mps - v)))
        out["stance_foot"] = max(out["stance_foot"], float(np.linalg.norm(kf.p_world_foot_m("right") - feet["right"])))
        foot_err = float(np.linalg.norm(kf.p_world_foot_m("left") - left))
        if 30 <= k < 70:
            out["swing_foot"] = max(out["swing_foot"], foot_err)
        elif k >= 80:  # 0.1 s after landing
            out["landed_foot"] = max(out["landed_foot"], foot_err)
    return out


def test_stance_switch_leaves_the_base_alone():
    # Measured: base 0.11 mm and 0.37 mm/s, swinging foot within 1.0 mm of its kinematics, landed foot
    # 0.1 mm, planted foot 0.07 mm.
    err = run_stance_switch(left_trust_in_swing=0.0)
    assert err["base_pos"] < 1e-3
    assert err["base_vel"] < 5e-3
    assert err["swing_foot"] < 3e-3  # follows its kinematics (7.5 mm per tick forward)
    assert err["landed_foot"] < 1e-3  # the new foothold
    assert err["stance_foot"] < 1e-3
    # the same motion with the swinging foot trusted as planted: its velocity (~0.75 m/s) pulls the base
    trusted = run_stance_switch(left_trust_in_swing=1.0)
    assert trusted["base_vel"] > 0.1


@pytest.mark.parametrize("cfg", [BaseKFConfig(accel_bias_walk_mps2=0.0, accel_bias_init_mps2=0.0),
                                 BaseKFConfig(accel_bias_walk_mps2=0.005, accel_bias_init_mps2=0.05)])
def test_covariance_stays_symmetric_positive_definite(cfg):
    rng = np.random.default_rng(0)
    p, v = np.array([0.0, 0.0, 0.75]), np.array([0.3, 0.0, 0.0])
    kf = started(p, v, cfg=cfg)
    n = 15 if cfg.has_accel_bias else 12
    for k in range(5000):
        trust = {"left": float((k // 40) % 2 == 0), "right": float((k // 40) % 2 == 1 or (k // 20) % 2 == 0)}
        R = rot_z(0.01 * k) @ rot_x(0.1 * np.sin(0.05 * k))
        p = p + v * DT_S
        kf.predict(rng.normal(0.0, 0.1, 3), DT_S, trust)
        r, vel = kinematics(R, p, v, FEET_WORLD_M)
        r = {s: r[s] + rng.normal(0.0, 0.003, 3) for s in SIDES}
        vel = {s: vel[s] + rng.normal(0.0, 0.05, 3) for s in SIDES}
        kf.correct(R, r, vel, trust)
        if k % 500 == 499:
            P = kf.P
            np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12 * np.abs(P).max())
            assert np.linalg.eigvalsh(0.5 * (P + P.T)[:n, :n]).min() > 0.0
            assert np.all(np.diag(P)[3:6] < 1e-3)  # the velocity is observed: its variance stays small
            assert P.shape == (n, n) and kf.x.shape == (n,)  # no bias state: the 12-state filter
    assert np.linalg.norm(kf.v_world_base_mps - v) < 0.1


BIAS_FIELDS = ("accel_bias_walk_mps2", "accel_bias_init_mps2")  # 0 allowed: no bias state


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(BaseKFConfig)])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_config_rejects_nonpositive_or_nonfinite(name, value):
    if value == 0.0 and name in BIAS_FIELDS:
        BaseKFConfig(**{name: value})
        return
    with pytest.raises(ValueError, match=f"BaseKFConfig.{name}"):
        BaseKFConfig(**{name: value})


def test_predict_subtracts_the_bias_hand_computed():
    # b = [0.5, 0, -1] set in the state: a - b = [1.5, 0, -3]; dt = 0.1, v0 = [0.5, -1, 0]:
    # p = p0 + v0 dt + (a - b) dt^2 / 2 = [1.05 + 0.0075, 1.9, 2.985], v = [0.65, -1, -0.3]; b unchanged
    kf = started(np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 0.0]), cfg=BaseKFConfig(accel_bias_init_mps2=0.05))
    kf.x[12:15] = [0.5, 0.0, -1.0]
    kf.predict(np.array([2.0, 0.0, -4.0]), 0.1, BOTH_DOWN)
    np.testing.assert_allclose(kf.p_world_base_m, [1.0575, 1.9, 2.985], rtol=0, atol=1e-12)
    np.testing.assert_allclose(kf.v_world_base_mps, [0.65, -1.0, -0.3], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(kf.accel_bias_world_mps2, [0.5, 0.0, -1.0])


def test_predict_covariance_with_the_bias_hand_computed():
    # F = [[I, dt, -dt^2/2], [0, I, -dt], [0, 0, I]] on (p, v, b), P0 = diag(sp^2, sv^2, sb^2):
    # P_pp = sp^2 + dt^2 sv^2 + dt^4 / 4 sb^2 + q_p, P_pv = dt sv^2 + dt^3 / 2 sb^2, P_pb = -dt^2 / 2 sb^2,
    # P_vv = sv^2 + dt^2 sb^2 + (sa dt)^2, P_vb = -dt sb^2, P_bb = sb^2 + q_b
    cfg = BaseKFConfig(accel_noise_mps2=0.5, base_pos_noise_m=0.01, accel_bias_walk_mps2=0.1, accel_bias_init_mps2=2.0)
    kf = BaseStateKF(cfg)
    kf.reset(np.zeros(3), np.zeros(3), {s: np.zeros(3) for s in SIDES}, std_pos_m=0.1, std_vel_mps=0.2)
    dt, sp2, sv2, sb2 = 0.1, 0.01, 0.04, 4.0
    kf.predict(np.zeros(3), dt, BOTH_DOWN)
    P = kf.P
    diag = {(0, 0): sp2 + dt ** 2 * sv2 + dt ** 4 / 4 * sb2 + 1e-4, (0, 3): dt * sv2 + dt ** 3 / 2 * sb2,
            (0, 12): -dt ** 2 / 2 * sb2, (3, 3): sv2 + dt ** 2 * sb2 + 0.05 ** 2, (3, 12): -dt * sb2,
            (12, 12): sb2 + 0.01}
    for (i, j), value in diag.items():
        for k in range(3):
            np.testing.assert_allclose(P[i + k, j + k], value, rtol=1e-12)
            np.testing.assert_allclose(P[j + k, i + k], value, rtol=1e-12)


def _standing_velocity_error(cfg: BaseKFConfig, bias_world_mps2: np.ndarray, steps: int) -> tuple[np.ndarray, BaseStateKF]:
    """A pelvis standing still on both feet, the accelerometer off by bias_world_mps2: the filter's
    velocity error (3,) after `steps` ticks of 10 ms, and the filter."""
    R, p = np.eye(3), np.array([0.0, 0.0, 0.75])
    kf = started(p, np.zeros(3), cfg=cfg)
    r, vel = kinematics(R, p, np.zeros(3), FEET_WORLD_M)
    for _ in range(steps):
        kf.predict(bias_world_mps2, DT_S, BOTH_DOWN)
        kf.correct(R, r, vel, BOTH_DOWN)
    return kf.v_world_base_mps, kf


def test_a_constant_accelerometer_bias_is_estimated_and_leaves_no_velocity_error():
    # gravity leaking through a 5 mrad roll error: 0.049 m/s^2 sideways. Without the bias state the
    # filter settles at a steady velocity error (the kinematics pull v back only as fast as the leak
    # pushes it); with it, b converges to the leak and the velocity error to 0.
    bias = np.array([0.0, 9.81 * 0.005, 0.03])
    v_plain, plain = _standing_velocity_error(BaseKFConfig(), bias, 1000)
    assert abs(v_plain[1]) > 1e-3 and abs(v_plain[2]) > 5e-4
    np.testing.assert_array_equal(plain.accel_bias_world_mps2, 0.0)
    v_bias, kf = _standing_velocity_error(BaseKFConfig(accel_bias_walk_mps2=0.005, accel_bias_init_mps2=0.05), bias, 1000)
    np.testing.assert_allclose(v_bias, 0.0, atol=1e-5)
    np.testing.assert_allclose(kf.accel_bias_world_mps2, bias, atol=1e-4)
