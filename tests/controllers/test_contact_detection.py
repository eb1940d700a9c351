"""Contact detection of `controllers.estimation.contact` on hand-made force sequences, and the foot
wrench from a leg's external joint torques."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.controllers.estimation.contact import (
    LEG_DAMPING,
    ContactDetector,
    ContactDetectorConfig,
    foot_forces_from_leg_residual,
)
from hybrid_cola.robots.g1 import SIDES

CFG = ContactDetectorConfig(force_on_support_N=40.0, force_on_swing_N=120.0, force_off_N=25.0)


def run(forces_N: list[float], planned: bool | None, start_in_contact: bool = False) -> list[bool]:
    """The left foot's contact per tick under the force sequence; the right foot held at 0 N."""
    det = ContactDetector(CFG)
    det.reset({"left": start_in_contact, "right": False})
    plan = None if planned is None else {"left": planned, "right": False}
    return [det.update({"left": f, "right": 0.0}, plan)["left"] for f in forces_N]


def test_defaults_and_start_standing():
    assert ContactDetectorConfig() == CFG
    det = ContactDetector()
    assert det.contact == {s: True for s in SIDES}
    det.reset({"left": False, "right": True})
    assert det.contact == {"left": False, "right": True}
    det.reset()
    assert det.contact == {"left": True, "right": True}


def test_planned_support_turns_on_above_support_threshold_with_hysteresis():
    forces = [0.0, 30.0, 40.0, 41.0, 30.0, 26.0, 25.0, 30.0, 39.0, 45.0]
    expect = [False, False, False, True, True, True, False, False, False, True]  # thresholds strict: > 40, > 25
    assert run(forces, planned=True) == expect


def test_planned_swing_needs_the_swing_threshold():
    forces = [41.0, 100.0, 120.0, 121.0, 60.0, 26.0, 24.0, 100.0]
    expect = [False, False, False, True, True, True, False, False]
    assert run(forces, planned=False) == expect


def test_swing_plan_keeps_a_foot_in_contact_until_force_off():
    # a foot already down when the plan says swing (a late lift-off) stays down until < 25 N
    assert run([100.0, 50.0, 26.0, 20.0, 50.0], planned=False, start_in_contact=True) == [True, True, True, False, False]


def test_no_plan_is_treated_as_support():
    forces = [0.0, 30.0, 41.0, 30.0, 24.0, 60.0]
    assert run(forces, planned=None) == run(forces, planned=True) == [False, False, True, True, False, True]


def test_feet_are_independent_and_update_returns_a_copy():
    det = ContactDetector(CFG)
    det.reset({"left": False, "right": False})
    out = det.update({"left": 50.0, "right": 50.0}, {"left": True, "right": False})
    assert out == {"left": True, "right": False}
    out["right"] = True
    assert det.contact == {"left": True, "right": False}
    out = det.update({"left": 10.0, "right": 130.0}, {"left": True, "right": False})
    assert out == {"left": False, "right": True}


@pytest.mark.parametrize("name", ["force_on_support_N", "force_on_swing_N", "force_off_N"])
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_config_rejects_negative_or_nonfinite(name, value):
    with pytest.raises(ValueError, match=f"ContactDetectorConfig.{name}"):
        ContactDetectorConfig(**{name: value})


def test_config_rejects_off_above_on():
    with pytest.raises(ValueError, match="force_off_N"):
        ContactDetectorConfig(force_on_support_N=40.0, force_on_swing_N=120.0, force_off_N=50.0)
    with pytest.raises(ValueError, match="force_off_N"):
        ContactDetectorConfig(force_on_support_N=140.0, force_on_swing_N=30.0, force_off_N=35.0)
    ContactDetectorConfig(force_on_support_N=40.0, force_on_swing_N=120.0, force_off_N=40.0)  # equal is allowed


def random_jacobian(rng: np.random.Generator, singular_values: np.ndarray) -> np.ndarray:
    U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    V, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    return U @ np.diag(singular_values) @ V.T


def test_foot_wrench_recovered_from_leg_torques():
    rng = np.random.default_rng(4)
    J = {s: random_jacobian(rng, np.linspace(0.5, 2.0, 6)) for s in SIDES}  # condition number 4
    w = {"left": np.array([3.0, -2.0, 170.0, 1.5, -4.0, 0.2]), "right": np.array([-1.0, 5.0, 150.0, -2.5, 3.0, -0.7])}
    tau = {s: J[s].T @ w[s] for s in SIDES}
    out = foot_forces_from_leg_residual(J, tau, damping=0.0)
    for s in SIDES:
        assert out[s].shape == (6,)
        np.testing.assert_allclose(out[s], w[s], rtol=0, atol=1e-10)
    # the default damping shrinks each singular direction by sigma^2 / (sigma^2 + damping): 4e-5 relative here
    damped = foot_forces_from_leg_residual(J, tau)
    for s in SIDES:
        np.testing.assert_allclose(damped[s], w[s], rtol=0, atol=1e-4 * np.linalg.norm(w[s]))


def test_foot_wrench_of_a_singular_leg_stays_bounded():
    # a straight knee: J_leg loses rank (singular value 1e-4); the torques' noise along it must not
    # become a kilonewton wrench: the damped solve gives it sigma / (sigma^2 + damping) <= 1 / (2 sqrt(damping))
    rng = np.random.default_rng(5)
    J = {s: random_jacobian(rng, np.array([2.0, 1.5, 1.0, 0.8, 0.6, 1e-4])) for s in SIDES}
    w = {s: rng.normal(0.0, 50.0, 6) for s in SIDES}
    noise_Nm = 0.5
    for s in SIDES:
        U, _, Vt = np.linalg.svd(J[s].T)
        u, v = U[:, -1], Vt[-1]  # the weak singular pair: wrench direction v -> torque direction u
        tau = J[s].T @ w[s] + noise_Nm * u
        plain = np.linalg.lstsq(J[s].T, tau, rcond=None)[0]
        damped = foot_forces_from_leg_residual({x: J[s] for x in SIDES}, {x: tau for x in SIDES})[s]
        assert np.linalg.norm(plain - w[s]) > 1000.0  # the plain solve: 0.5 N m / 1e-4 m = 5 kN
        visible = w[s] - (v @ w[s]) * v  # what the torques can tell of the wrench
        bound = noise_Nm / (2.0 * np.sqrt(LEG_DAMPING)) + 4e-4 * np.linalg.norm(w[s])
        assert np.linalg.norm(damped - visible) < bound
        assert np.linalg.norm(plain - w[s]) > 10.0 * bound
        np.testing.assert_allclose(J[s].T @ damped, tau, atol=noise_Nm + 0.1)  # still explains the torques
