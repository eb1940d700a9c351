"""`controllers.estimation.StateEstimator` on the G1 model: the feet relative to the pelvis (nominal
pose, a finite-difference check of their velocity), and a robot standing still on the torques that
hold it (velocity stays zero, the observer's foot forces carry the weight)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hybrid_cola.controllers.estimation.readings import ImuReading, SensorReadings
from hybrid_cola.controllers.estimation.state_estimator import EstimatedState, StateEstimator, StateEstimatorConfig
from hybrid_cola.robots.g1 import NUM_JOINTS, SIDES, load_g1
from hybrid_cola.robots.models import pinocchio_model, quat_wxyz_to_matrix
from hybrid_cola.types import GRAVITY_MPS2

BOTH_SUPPORT = {"left": True, "right": True}


@pytest.fixture(scope="module")
def model():
    return pinocchio_model()[0]


@pytest.fixture(scope="module")
def nominal_rad() -> np.ndarray:
    q = load_g1().nominal_joint_pos_rad()
    assert q.shape == (NUM_JOINTS,)
    return q


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rotation_of(w: np.ndarray) -> np.ndarray:
    """exp(skew(w)) (Rodrigues)."""
    angle = float(np.linalg.norm(w))
    K = skew(w / angle)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def test_feet_relative_at_the_nominal_pose(model, nominal_rad):
    est = StateEstimator(model=model)
    r, vel = est.feet_relative(nominal_rad, np.zeros(NUM_JOINTS), np.zeros(3))
    # measured: (0.048, +-0.119, -0.753) m: below the pelvis, mirror-symmetric
    for s in SIDES:
        assert r[s].shape == (3,) and vel[s].shape == (3,)
        assert -0.80 < r[s][2] < -0.70
        assert abs(r[s][0]) < 0.1
        np.testing.assert_array_equal(vel[s], 0.0)
    assert 0.05 < r["left"][1] < 0.2
    np.testing.assert_allclose(r["left"] * [1, -1, 1], r["right"], atol=1e-9)
    # independent of the base: the same as Pinocchio's foot frames of the pelvis at the origin
    d = model.createData()
    pin.framesForwardKinematics(model, d, np.concatenate([np.zeros(3), [0.0, 0.0, 0.0, 1.0], nominal_rad]))
    for s in SIDES:
        np.testing.assert_allclose(r[s], d.oMf[model.getFrameId(f"{s}_foot")].translation, atol=1e-12)


def test_gyro_alone_gives_omega_cross_r(model, nominal_rad):
    est = StateEstimator(model=model)
    w = np.array([0.0, 0.0, 1.0])
    r, vel = est.feet_relative(nominal_rad, np.zeros(NUM_JOINTS), w)
    for s in SIDES:
        np.testing.assert_allclose(vel[s], [-r[s][1], r[s][0], 0.0], atol=1e-12)  # (0, 0, 1) x r
    w = np.array([0.3, -0.2, 0.5])
    r, vel = est.feet_relative(nominal_rad, np.zeros(NUM_JOINTS), w)
    for s in SIDES:
        np.testing.assert_allclose(vel[s], np.cross(w, r[s]), atol=1e-12)


def test_foot_velocity_is_the_derivative_of_the_foot_position(model, nominal_rad):
    # the pelvis rotating at the gyro rate, the joints moving at qd: the foot's position in the axes
    # the pelvis had at t = 0 is R(w t) r(q + qd t); its derivative at 0 is w x r + J qd
    est = StateEstimator(model=model)
    rng = np.random.default_rng(7)
    h = 1e-5
    for _ in range(3):
        q = nominal_rad + rng.uniform(-0.2, 0.2, NUM_JOINTS)
        qd = rng.normal(0.0, 1.0, NUM_JOINTS)
        w = rng.normal(0.0, 1.0, 3)
        _, vel = est.feet_relative(q, qd, w)
        r_plus, _ = est.feet_relative(q + qd * h, qd, w)
        r_minus, _ = est.feet_relative(q - qd * h, qd, w)
        for s in SIDES:
            fd = (rotation_of(w * h) @ r_plus[s] - rotation_of(-w * h) @ r_minus[s]) / (2.0 * h)
            assert np.linalg.norm(vel[s]) > 0.3
            np.testing.assert_allclose(vel[s], fd, rtol=0, atol=1e-6 * np.linalg.norm(vel[s]))


def static_torques_Nm(model, q_pin: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Joint torques (29,) that hold the robot still at q_pin on both feet, and each foot's ground
    wrench (6,) (world axes, at the foot frame): g(q) = S^T tau + J_feet^T lambda, lambda of least norm."""
    d = model.createData()
    g = pin.computeGeneralizedGravity(model, d, q_pin)
    pin.computeJointJacobians(model, d, q_pin)
    pin.framesForwardKinematics(model, d, q_pin)
    J = np.vstack([pin.getFrameJacobian(model, d, model.getFrameId(f"{s}_foot"), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                   for s in SIDES])  # (12, 35)
    lam = np.linalg.lstsq(J[:, :6].T, g[:6], rcond=None)[0]
    tau = g[6:] - J[:, 6:].T @ lam
    np.testing.assert_allclose(J.T @ lam + np.concatenate([np.zeros(6), tau]), g, atol=1e-9)
    return tau, {s: lam[6 * i:6 * i + 6] for i, s in enumerate(SIDES)}


def standing_readings(t_s: float, quat_wxyz: np.ndarray, joint_pos_rad: np.ndarray, tau_Nm: np.ndarray) -> SensorReadings:
    R = quat_wxyz_to_matrix(quat_wxyz)
    imu = ImuReading(quat_wxyz.copy(), np.zeros(3), R.T @ np.array([0.0, 0.0, GRAVITY_MPS2]))  # specific force: up
    return SensorReadings(t_s, imu, joint_pos_rad.copy(), np.zeros(NUM_JOINTS), tau_Nm.copy())


@pytest.fixture(scope="module")
def standing(model, nominal_rad):
    """A pelvis rolled 8 deg at (0.1, 0.2, 0.75) m, at the nominal joint angles, held by static torques."""
    roll = np.deg2rad(8.0)
    quat = np.array([np.cos(roll / 2), np.sin(roll / 2), 0.0, 0.0])
    p = np.array([0.1, 0.2, 0.75])
    tau, wrench = static_torques_Nm(model, np.concatenate([p, quat[[1, 2, 3, 0]], nominal_rad]))
    return quat, p, tau, wrench


def test_standing_still_stays_still(model, nominal_rad, standing):
    quat, p, tau, wrench = standing
    R = quat_wxyz_to_matrix(quat)
    est = StateEstimator(StateEstimatorConfig(), model=model)
    start = est.reset(standing_readings(0.0, quat, nominal_rad, tau), p)
    assert isinstance(start, EstimatedState)
    r, _ = est.feet_relative(nominal_rad, np.zeros(NUM_JOINTS), np.zeros(3))
    for s in SIDES:
        np.testing.assert_allclose(start.foot_pos_world_m[s], p + R @ r[s], atol=1e-12)
    out = []
    for k in range(1, 101):
        out.append(est.update(standing_readings(0.01 * k, quat, nominal_rad, tau), BOTH_SUPPORT))
    last = out[-1]
    assert last.t_s == pytest.approx(1.0)
    # the gravity-compensated accelerometer (R f + g = 0) and planted feet: no motion
    assert max(float(np.linalg.norm(e.v_world_base_mps)) for e in out) < 1e-9
    np.testing.assert_allclose(last.p_world_base_m, p, atol=1e-9)
    for s in SIDES:
        np.testing.assert_allclose(last.foot_pos_world_m[s], start.foot_pos_world_m[s], atol=1e-9)
    np.testing.assert_array_equal(last.quat_world_base_wxyz, quat)
    # the observer's foot forces converge to the ground's normal forces, summing to the weight (327 N)
    mass_kg = pin.computeTotalMass(model)
    for s in SIDES:
        assert last.foot_force_N[s] == pytest.approx(wrench[s][2], rel=2e-3)  # the damped leg solve (contact.LEG_DAMPING)
        assert last.foot_force_N[s] > 100.0
    assert sum(last.foot_force_N.values()) == pytest.approx(mass_kg * GRAVITY_MPS2, rel=2e-3)
    assert all(e.contact == BOTH_SUPPORT for e in out[1:])


def test_first_update_after_reset_keeps_both_feet_down(model, nominal_rad, standing):
    quat, p, tau, _ = standing
    est = StateEstimator(model=model)
    est.reset(standing_readings(0.0, quat, nominal_rad, tau), p)
    first = est.update(standing_readings(0.01, quat, nominal_rad, tau), BOTH_SUPPORT)
    assert first.contact == BOTH_SUPPORT


def test_update_before_reset_raises(model, nominal_rad):
    est = StateEstimator(model=model)
    with pytest.raises(RuntimeError, match="before reset"):
        est.update(standing_readings(0.0, np.array([1.0, 0.0, 0.0, 0.0]), nominal_rad, np.zeros(NUM_JOINTS)))


def test_pin_state_conventions():
    # yaw +90 deg: world +x is pelvis -y; quaternion reordered to (x, y, z, w); the gyro as angular part
    c = np.sqrt(0.5)
    est = EstimatedState(t_s=0.0, p_world_base_m=np.array([0.1, 0.2, 0.7]), v_world_base_mps=np.array([1.0, 0.0, 0.0]),
                         quat_world_base_wxyz=np.array([c, 0.0, 0.0, c]), gyro_base_radps=np.array([0.1, 0.2, 0.3]),
                         foot_force_N={s: 0.0 for s in SIDES}, contact={s: True for s in SIDES},
                         foot_pos_world_m={s: np.zeros(3) for s in SIDES})
    qj, vj = np.arange(NUM_JOINTS) * 0.01, np.arange(NUM_JOINTS) * -0.02
    q, v = est.pin_state(qj, vj)
    assert q.shape == (36,) and v.shape == (35,)
    np.testing.assert_allclose(q[:7], [0.1, 0.2, 0.7, 0.0, 0.0, c, c])
    np.testing.assert_allclose(v[:6], [0.0, -1.0, 0.0, 0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_array_equal(q[7:], qj)
    np.testing.assert_array_equal(v[6:], vj)


@pytest.mark.parametrize("kwargs", [{"dt_s": 0.0}, {"observer_gain_per_s": 0.0}, {"observer_gain_per_s": 100.0}])
def test_config_validation(kwargs):
    with pytest.raises(ValueError, match="StateEstimatorConfig"):
        StateEstimatorConfig(**kwargs)
