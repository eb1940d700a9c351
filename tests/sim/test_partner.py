"""Partner controller: hand-computed PID/PD outputs over a few steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_cola.sim.partner import GRAVITY_MPS2, PartnerController, PartnerGains, PartnerState, PartnerWrench, wrap_angle_rad
from hybrid_cola.types import PartnerReference

DT_S = 0.01
MASS_KG = 2.0


def _state(z=0.7, vel=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0, ground=0.0) -> PartnerState:
    return PartnerState(np.array([1.0, 0.0, z]), np.array(vel, dtype=float), yaw, yaw_rate, ground)


def _ref(vel_xy=(0.0, 0.0), yaw_rate=0.0, height=0.7) -> PartnerReference:
    return PartnerReference(np.array(vel_xy, dtype=float), yaw_rate, height)


def _controller(mass_kg=MASS_KG, gains=PartnerGains()) -> PartnerController:
    return PartnerController(gains, DT_S, mass_kg)


def test_default_gains_match_release():
    g = PartnerGains()
    height = (g.height_kp_Npm, g.height_kd_Nspm, g.height_force_max_N, g.height_target_rate_max_mps)
    assert height == (800, 35, 300, 0.2)
    velocity = (g.vel_kp_Nspm, g.vel_ki_Npm, g.vel_kd_Ns2pm, g.vel_force_max_N, g.vel_integral_max_N)
    assert velocity == (30, 60, 0.1, 100, 15)
    assert (g.yaw_kp_Nmprad, g.yaw_kd_Nmsprad, g.yaw_torque_max_Nm) == (40, 4, 10)


def test_scaled_multiplies_gains_not_limits():
    g = PartnerGains().scaled(1.2)
    assert g.height_kp_Npm == pytest.approx(960.0)
    assert g.height_kd_Nspm == pytest.approx(42.0)
    assert g.vel_kp_Nspm == pytest.approx(36.0)
    assert g.vel_ki_Npm == pytest.approx(72.0)
    assert g.vel_kd_Ns2pm == pytest.approx(0.12)
    assert g.yaw_kp_Nmprad == pytest.approx(48.0)
    assert g.yaw_kd_Nmsprad == pytest.approx(4.8)
    assert (g.height_force_max_N, g.height_target_rate_max_mps, g.vel_force_max_N,
            g.vel_integral_max_N, g.yaw_torque_max_Nm) == (300, 0.2, 100, 15, 10)
    with pytest.raises(ValueError, match="factor"):
        PartnerGains().scaled(0.0)


def test_invalid_config_raises_naming_field():
    with pytest.raises(ValueError, match="vel_kp_Nspm"):
        PartnerGains(vel_kp_Nspm=-1.0)
    with pytest.raises(ValueError, match="height_force_max_N"):
        PartnerGains(height_force_max_N=0.0)
    with pytest.raises(ValueError, match="dt_s"):
        PartnerController(PartnerGains(), 0.0, 1.0)
    with pytest.raises(ValueError, match="supported_mass_kg"):
        PartnerController(PartnerGains(), DT_S, -1.0)
    with pytest.raises(ValueError, match="pos_end_world_m"):
        PartnerState(np.zeros(2), np.zeros(3), 0.0, 0.0)


def test_gravity_feed_forward_at_rest():
    wrench = _controller().step(_ref(height=0.7), _state(z=0.7))
    assert isinstance(wrench, PartnerWrench)
    np.testing.assert_allclose(wrench.force_world_N, [0.0, 0.0, MASS_KG * GRAVITY_MPS2])
    assert wrench.force_world_N[2] == pytest.approx(19.62)
    assert wrench.yaw_torque_Nm == 0.0


def test_height_target_is_rate_limited():
    ctrl = _controller()
    # Target starts at the measured 0.70 m and moves 0.2 m/s * 0.01 s = 2 mm per step towards 0.80.
    f1 = ctrl.step(_ref(height=0.8), _state(z=0.7)).force_world_N[2]
    assert ctrl.height_target_m == pytest.approx(0.702)
    assert f1 == pytest.approx(800 * 0.002 + 35 * 0.2 + 19.62)  # 28.22
    f2 = ctrl.step(_ref(height=0.8), _state(z=0.7)).force_world_N[2]
    assert ctrl.height_target_m == pytest.approx(0.704)
    assert f2 == pytest.approx(800 * 0.004 + 35 * 0.2 + 19.62)  # 29.82


def test_height_target_stops_at_reference_and_damps_velocity():
    ctrl = _controller()
    ctrl.step(_ref(height=0.701), _state(z=0.7))  # 1 mm < 2 mm: reached in one step
    assert ctrl.height_target_m == pytest.approx(0.701)
    # Second step: target holds (rate 0); moving up at 0.1 m/s at 0.7005 m.
    f = ctrl.step(_ref(height=0.701), _state(z=0.7005, vel=(0, 0, 0.1))).force_world_N[2]
    assert f == pytest.approx(800 * 0.0005 - 35 * 0.1 + 19.62)  # 16.52


def test_height_uses_ground_below_end():
    ctrl = _controller()
    ctrl.step(_ref(height=0.7), _state(z=1.0, ground=0.3))
    assert ctrl.height_target_m == pytest.approx(0.7)


def test_height_force_clamped_both_signs():
    assert _controller(mass_kg=40.0).step(_ref(), _state()).force_world_N[2] == pytest.approx(300.0)
    assert _controller().step(_ref(), _state(vel=(0, 0, 20.0))).force_world_N[2] == pytest.approx(-300.0)


def test_velocity_pid_in_object_heading_frame():
    ctrl = _controller()
    yaw = math.pi / 2  # object +x is world +y
    ref = _ref(vel_xy=(0.2, 0.0))
    # Step 1: error (0, 0.2): P 6, I 60*0.2*0.01 = 0.12, no D on the first step.
    f1 = ctrl.step(ref, _state(yaw=yaw)).force_xy_world_N
    np.testing.assert_allclose(f1, [0.0, 6.12], atol=1e-12)
    # Step 2: same error: I 0.24, D 0.
    f2 = ctrl.step(ref, _state(yaw=yaw)).force_xy_world_N
    np.testing.assert_allclose(f2, [0.0, 6.24], atol=1e-12)
    # Step 3: moving at 0.1 m/s along world y: error 0.1: P 3, I 0.30, D 0.1*(0.1-0.2)/0.01 = -1.
    f3 = ctrl.step(ref, _state(vel=(0.0, 0.1, 0.0), yaw=yaw)).force_xy_world_N
    np.testing.assert_allclose(f3, [0.0, 2.30], atol=1e-12)


def test_velocity_integral_clamped_per_axis():
    ctrl = _controller()
    ref = _ref(vel_xy=(1.0, -0.1))
    for _ in range(30):  # x integral grows 0.6 N per step and saturates at 15 N after 25 steps
        f = ctrl.step(ref, _state()).force_xy_world_N
    # x: 30 + 15 (clamped); y: -3 + 30 * 60 * (-0.1) * 0.01 = -3 - 1.8
    np.testing.assert_allclose(f, [45.0, -4.8], atol=1e-12)


def test_velocity_force_norm_clamped():
    # Error (3, 4) m/s: P (90, 120) + I (1.8, 2.4), norm 153 > 100 -> 100 N along (3, 4) / 5.
    f = _controller().step(_ref(vel_xy=(3.0, 4.0)), _state()).force_xy_world_N
    np.testing.assert_allclose(f, [60.0, 80.0])


def test_yaw_pd_integrates_target_and_wraps():
    ctrl = _controller()
    ref = _ref(yaw_rate=0.5)
    # Step 1: target 3.1 + 0.005; torque 40 * 0.005 + 4 * 0.5 = 2.2.
    assert ctrl.step(ref, _state(yaw=3.1)).yaw_torque_Nm == pytest.approx(2.2)
    assert ctrl.yaw_target_rad == pytest.approx(3.105)
    # Step 2: target 3.11; the object has turned through pi to -3.13 (= 3.1532): error 3.11 - 3.1532.
    torque = ctrl.step(ref, _state(yaw=-3.13, yaw_rate=0.5)).yaw_torque_Nm
    assert torque == pytest.approx(40 * (3.11 + 3.13 - 2 * math.pi))  # -1.7274, not +248 clamped
    # Steps until the target crosses pi: it stays wrapped in [-pi, pi).
    for _ in range(10):
        ctrl.step(ref, _state(yaw=-3.13, yaw_rate=0.5))
    assert ctrl.yaw_target_rad == pytest.approx(3.16 - 2 * math.pi)


def test_yaw_torque_clamped():
    assert _controller().step(_ref(yaw_rate=0.5), _state(yaw_rate=-10.0)).yaw_torque_Nm == pytest.approx(10.0)
    assert _controller().step(_ref(yaw_rate=-0.5), _state(yaw_rate=10.0)).yaw_torque_Nm == pytest.approx(-10.0)


def test_reset_clears_state():
    ctrl = _controller()
    ref = _ref(vel_xy=(0.2, 0.0), yaw_rate=0.5, height=0.8)
    first = ctrl.step(ref, _state())
    for _ in range(5):
        ctrl.step(ref, _state())
    ctrl.reset()
    assert ctrl.height_target_m is None and ctrl.yaw_target_rad is None
    again = ctrl.step(ref, _state())
    np.testing.assert_allclose(again.force_world_N, first.force_world_N)
    assert again.yaw_torque_Nm == pytest.approx(first.yaw_torque_Nm)


def test_wrap_angle():
    assert wrap_angle_rad(math.pi) == pytest.approx(-math.pi)
    assert wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle_rad(-0.1) == pytest.approx(-0.1)
