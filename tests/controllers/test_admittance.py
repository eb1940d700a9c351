"""Admittance law (step responses, dead-band, limits, yaw, vertical channel) with hand-computed numbers,
and the registered controllers `locomotion`, `admittance`, `admittance-ft` on a real observation."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.controllers.admittance import (
    AdmittanceConfig,
    AdmittanceController,
    HandLoads,
    admittance_step,
    apply_deadband,
    heading_yaw_rad,
    interaction_wrench,
    root_height_offset_m,
)
from hybrid_cola.controllers.base import Observation, Proprioception
from hybrid_cola.registry import CONTROLLERS, make_controller
from hybrid_cola.robots.g1 import SIDES
from hybrid_cola.types import RobotCommand

DT = 0.005


class FixedSource:
    """A wrench source returning a settable load (hands at +-0.2 m beside a point 0.3 m ahead of the pelvis)."""

    needs_wrist_ft = False

    def __init__(self):
        self.wrench = {s: np.zeros(6) for s in SIDES}
        self.pos = {"left": np.array([0.3, 0.2, 0.0]), "right": np.array([0.3, -0.2, 0.0])}

    def reset(self):
        return None

    def set_force(self, left_N, right_N):
        self.wrench = {"left": np.r_[left_N, 0, 0, 0].astype(float), "right": np.r_[right_N, 0, 0, 0].astype(float)}

    def update(self, obs):
        return HandLoads({s: w.copy() for s, w in self.wrench.items()}, {s: p.copy() for s, p in self.pos.items()})


def _obs(t_s: float, yaw_rad: float = 0.0) -> Observation:
    z = np.zeros(29)
    quat = np.array([np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)])
    p = Proprioception(t_s, z.copy(), z.copy(), quat, np.zeros(3), np.array([0, 0, -1.0]), z.copy(), z.copy(), z.copy(),
                       np.zeros(3), np.zeros(3))
    return Observation(proprio=p, goal=RobotCommand())


def _run(ctrl: AdmittanceController, n_ticks: int, t0: float = 0.0, yaw_rad: float = 0.0):
    out = []
    for k in range(n_ticks):
        out.append(ctrl.act(_obs(t0 + k * DT, yaw_rad)).command)
    return out


def _controller(**kw) -> tuple[AdmittanceController, FixedSource]:
    src = FixedSource()
    return AdmittanceController("admittance-test", src, AdmittanceConfig(**{"dt_s": DT, **kw})), src


# -- pure functions ----------------------------------------------------------------------------------
def test_deadband_subtracts_the_width_and_keeps_the_direction():
    np.testing.assert_allclose(apply_deadband([6.0, 8.0], 3.0), [4.2, 5.6])  # |F| = 10 -> 7
    np.testing.assert_allclose(apply_deadband([1.0, -2.0], 3.0), [0.0, 0.0])
    np.testing.assert_allclose(apply_deadband(-2.0, 0.5), [-1.5])


def test_step_response_is_the_first_order_law():
    # M 10 kg, D 50 N s/m, F 10 N from rest: v(t) = 0.2 (1 - exp(-5 t)); acc 1 m/s^2 < 2: limit inactive
    v = np.zeros(1)
    for _ in range(40):  # t = 0.2 s
        v = admittance_step(v, 10.0, 10.0, 50.0, DT, acc_limit=2.0, speed_limit=0.5)
    assert v[0] == pytest.approx(0.2 * (1 - np.exp(-1.0)), rel=1e-9)  # 0.12642
    for _ in range(1000):
        v = admittance_step(v, 10.0, 10.0, 50.0, DT, 2.0, 0.5)
    assert v[0] == pytest.approx(0.2, rel=1e-9)


def test_acceleration_and_speed_limits():
    # F 100 N on M 10 kg: 10 m/s^2 wanted, 2 allowed: v = 2 t (0.1 s -> 0.2 m/s); then |v| <= 0.5
    v = np.zeros(2)
    for _ in range(20):
        v = admittance_step(v, [60.0, 80.0], 10.0, 50.0, DT, acc_limit=2.0, speed_limit=0.5)
    np.testing.assert_allclose(v, [0.12, 0.16], rtol=1e-9)  # norm 0.2 along (0.6, 0.8)
    for _ in range(400):
        v = admittance_step(v, [60.0, 80.0], 10.0, 50.0, DT, 2.0, 0.5)
    np.testing.assert_allclose(v, [0.3, 0.4], rtol=1e-9)  # 2 m/s wanted, norm clamped to 0.5


def test_yaw_and_interaction_wrench():
    assert heading_yaw_rad(np.array([np.cos(0.3), 0, 0, np.sin(0.3)])) == pytest.approx(0.6)
    w = {"left": np.array([-5.0, 0, 1.0, 0, 0, 0.25]), "right": np.array([5.0, 0, 1.0, 0, 0, 0.0])}
    pos = {"left": np.array([1.3, 0.2, 0.9]), "right": np.array([1.3, -0.2, 0.9])}
    force, tau_z = interaction_wrench(w, pos, np.array([1.0, 0.0, 0.7]))
    np.testing.assert_allclose(force, [0.0, 0.0, 2.0])
    # (r x F)_z = rx Fy - ry Fx: left -0.2 * -5 = 1, right 0.2 * 5 = 1, plus the hand torque 0.25
    assert tau_z == pytest.approx(2.25)
    assert root_height_offset_m(-50.0, 250.0, 0.0) == pytest.approx(-0.2)
    assert root_height_offset_m(-10.0, 250.0, 2.0) == pytest.approx(-8.0 / 250.0)


# -- the controller ------------------------------------------------------------------------------------
def test_controller_steady_state_deadband_and_heading_frame():
    ctrl, src = _controller(mass_kg=10.0, damping_Nspm=50.0, force_deadband_N=3.0)
    src.set_force([5.0, 0, 0], [5.0, 0, 0])  # 10 N forward -> (10 - 3) / 50 = 0.14 m/s
    cmd = _run(ctrl, 1200)
    assert cmd[-1].vx_mps == pytest.approx(0.14, rel=1e-6)
    assert cmd[-1].vy_mps == pytest.approx(0.0, abs=1e-12)
    assert cmd[-1].wz_radps == pytest.approx(0.0, abs=1e-12)
    ctrl.reset()
    src.set_force([1.0, 0, 0], [1.0, 0, 0])  # 2 N < 3 N dead-band
    assert _run(ctrl, 200)[-1].vx_mps == 0.0
    # robot yawed +90 deg: a world +y pull is straight ahead in the heading frame
    ctrl.reset()
    src.set_force([0, 5.0, 0], [0, 5.0, 0])
    src.pos = {"left": np.array([0.2, 0.3, 0.0]), "right": np.array([-0.2, 0.3, 0.0])}  # hands ahead (+y)
    cmd = _run(ctrl, 1200, yaw_rad=np.pi / 2)
    assert cmd[-1].vx_mps == pytest.approx(0.14, rel=1e-6)
    assert cmd[-1].vy_mps == pytest.approx(0.0, abs=1e-9)


def test_leader_adds_the_goal_to_the_admittance_command():
    goal = RobotCommand(vx_mps=0.4, vy_mps=-0.1, wz_radps=0.2, root_height_m=0.66)
    ctrl, src = _controller(mass_kg=10.0, damping_Nspm=50.0, force_deadband_N=3.0, goal_feedforward=True)
    out = [ctrl.act(Observation(proprio=_obs(k * DT).proprio, goal=goal)).command for k in range(1200)]
    assert out[-1].as_array() == pytest.approx(goal.as_array(), abs=1e-12)  # no force: the goal as it is
    src.set_force([-5.0, 0, 0], [-5.0, 0, 0])  # the partner holds back with 10 N: (10 - 3) / 50 = 0.14 m/s less
    out = [ctrl.act(Observation(proprio=_obs(6.0 + k * DT).proprio, goal=goal)).command for k in range(1200)]
    assert out[-1].vx_mps == pytest.approx(0.4 - 0.14, rel=1e-6)
    assert (out[-1].vy_mps, out[-1].wz_radps, out[-1].root_height_m) == pytest.approx((-0.1, 0.2, 0.66), abs=1e-9)
    follower, src = _controller(goal_feedforward=False)
    assert follower.act(Observation(proprio=_obs(0.0).proprio, goal=goal)).command.vx_mps == 0.0  # ignores the goal


def test_controller_yaw_law():
    # opposite x forces on the hands (+-0.2 m beside): tau_z = 2 N m, dead-band 0.5 -> 1.5 N m;
    # J 2, D_yaw 10: w(t) = 0.15 (1 - exp(-5 t)); no net force -> no translation
    ctrl, src = _controller(yaw_inertia_kgm2=2.0, yaw_damping_Nmsprad=10.0, torque_deadband_Nm=0.5)
    src.set_force([-5.0, 0, 0], [5.0, 0, 0])
    cmd = _run(ctrl, 40)
    assert cmd[-1].wz_radps == pytest.approx(0.15 * (1 - np.exp(-1.0)), rel=1e-9)
    assert cmd[-1].vx_mps == 0.0
    cmd = _run(ctrl, 1200, t0=40 * DT)
    assert cmd[-1].wz_radps == pytest.approx(0.15, rel=1e-6)


def test_controller_vertical_offset_after_settling_with_clamp_and_rate_limit():
    cfg = dict(vertical_stiffness_Npm=250.0, vertical_deadband_N=0.0, vertical_filter_s=0.0, settle_s=1.0,
               root_height_rate_mps=0.1)
    ctrl, src = _controller(**cfg)
    src.set_force([0, 0, -12.0], [0, 0, -12.0])  # the load before settling is the baseline
    cmd = _run(ctrl, 201)  # t = 0 .. 1.0 s: baseline captured at t = 1.0
    assert cmd[-1].root_height_m == pytest.approx(0.72)
    src.set_force([0, 0, -17.0], [0, 0, -17.0])  # 10 N more down: -10 / 250 = -0.04 m
    cmd = _run(ctrl, 100, t0=1.0 + DT)
    assert cmd[0].root_height_m == pytest.approx(0.72 - 0.1 * DT)  # rate-limited: 0.1 m/s
    assert cmd[-1].root_height_m == pytest.approx(0.68)
    src.set_force([0, 0, -37.0], [0, 0, -37.0])  # 50 N more: -0.2 m -> 0.52, clamped to 0.55
    cmd = _run(ctrl, 400, t0=1.5 + DT)
    assert cmd[-1].root_height_m == pytest.approx(0.55)
    src.set_force([0, 0, 0.0], [0, 0, 0.0])  # 24 N lighter: +0.096 -> 0.816, clamped to 0.76
    cmd = _run(ctrl, 400, t0=3.5 + DT)  # 0.55 + 0.1 m/s * 2 s on the way up
    assert cmd[-1].root_height_m == pytest.approx(0.75)
    cmd = _run(ctrl, 100, t0=5.5 + DT)
    assert cmd[-1].root_height_m == pytest.approx(0.76)


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="damping_Nspm"):
        AdmittanceConfig(damping_Nspm=0.0)
    with pytest.raises(ValueError, match="force_deadband_N"):
        AdmittanceConfig(force_deadband_N=-1.0)
    with pytest.raises(ValueError, match="root_height_range_m"):
        AdmittanceConfig(root_height_range_m=(0.7, 0.6))


# -- registered controllers on a real observation ------------------------------------------------------
def test_registered_controllers_act_on_a_real_observation():
    from hybrid_cola.sim.episode import EpisodeConfig
    from hybrid_cola.sim.episode import EpisodeSim as _Episode

    assert {"locomotion", "admittance", "admittance-ft"} <= set(CONTROLLERS)
    ep = _Episode(EpisodeConfig(controller="wbc", scenario="stand", object="box", duration_s=1.0, state="true"))
    ft = ep.wrist_ft()
    for name, needs_ft in (("locomotion", False), ("admittance", False), ("admittance-ft", True),
                           ("admittance-leader", False)):
        ctrl = make_controller(name)
        assert ctrl.name == name and ctrl.needs_wrist_ft is needs_ft and ctrl.needs_privileged is False
        for k in range(3):
            obs = Observation(proprio=ep.proprioception(k * DT), goal=RobotCommand(vx_mps=0.3, root_height_m=0.6),
                              wrist_ft=ft if needs_ft else None)
            action = ctrl.act(obs)
        assert set(action.hand_wrench_world) == set(SIDES)
        for s in SIDES:
            assert action.hand_wrench_world[s].shape == (6,) and np.all(np.isfinite(action.hand_wrench_world[s]))
            np.testing.assert_allclose(action.hand_wrench_world[s], ctrl.last_estimate_world[s])
        # followers ignore the goal command, the leader adds it; at rest the admittance has not moved yet
        goal = [0.3, 0.0, 0.0, 0.6] if name == "admittance-leader" else [0.0, 0.0, 0.0, 0.72]
        assert action.command.as_array()[:3].tolist() == pytest.approx(goal[:3], abs=0.05)
        assert action.command.root_height_m == pytest.approx(goal[3], abs=1e-3)
        if needs_ft:
            np.testing.assert_allclose(action.hand_wrench_world["left"], ft.wrench_left_world)


def test_admittance_ft_requires_the_sensor():
    ctrl = make_controller("admittance-ft")
    with pytest.raises(ValueError, match="wrist_ft"):
        ctrl.act(_obs(0.0))
