"""The following partner (`sim.follower_partner`): its admittance on hand-made forces (it accelerates
as F / M and settles at F / D), its weight support, height range and per-seed parameters, and one
short real `lead` episode in which the robot leads and the partner follows."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hybrid_cola.sim.episode import EpisodeConfig, EpisodeSim
from hybrid_cola.sim.follower_partner import FollowerParams, FollowerPartner
from hybrid_cola.types import GRAVITY_MPS2

DT = 0.005
MASS, DAMPING = 15.0, 60.0
SUPPORTED_KG = 2.5


def _partner(**kw) -> FollowerPartner:
    params = FollowerParams(**{"mass_kg": MASS, "damping_Nspm": DAMPING, **kw})
    return FollowerPartner(params, DT, SUPPORTED_KG, end_height_m=0.75)


def _weight_N() -> float:
    return SUPPORTED_KG * GRAVITY_MPS2


def test_a_pull_accelerates_it_as_f_over_m_and_it_settles_at_f_over_d():
    follower = _partner()
    pull_N = 12.0  # the object pulls the human forward: the partner applies -12 N on the object
    applied = np.array([-pull_N, 0.0, _weight_N()])
    ref = follower.reference(applied, 0.0, object_yaw_rad=0.0, level_height_m=0.75)
    assert ref.vel_xy_object_mps[0] == pytest.approx(DT * pull_N / MASS, rel=1e-12)  # one Euler step from rest
    assert ref.vel_xy_object_mps[1] == 0.0
    for _ in range(int(10.0 / DT)):  # 10 s = 40 time constants M / D
        ref = follower.reference(applied, 0.0, object_yaw_rad=0.0, level_height_m=0.75)
    assert ref.vel_xy_object_mps[0] == pytest.approx(pull_N / DAMPING, rel=1e-9)  # 0.2 m/s
    assert ref.end_height_m == pytest.approx(0.75, abs=1e-12)  # the weight share alone moves nothing
    # after one time constant M / D (50 steps) the Euler-discretised first-order law has covered
    # 1 - (1 - dt D / M)^50 = 0.6358 of the way (1 - e^-1 = 0.6321 in continuous time)
    follower = _partner()
    for _ in range(50):
        ref = follower.reference(applied, 0.0, object_yaw_rad=0.0, level_height_m=0.75)
    assert ref.vel_xy_object_mps[0] == pytest.approx(pull_N / DAMPING * (1.0 - (1.0 - DT * DAMPING / MASS) ** 50), rel=1e-12)
    assert ref.vel_xy_object_mps[0] == pytest.approx(pull_N / DAMPING * (1.0 - math.exp(-1.0)), rel=6e-3)


def test_the_reference_is_in_the_object_heading_frame():
    follower = _partner()
    applied = np.array([0.0, -6.0, _weight_N()])  # pulled towards world +y
    for _ in range(4000):
        ref = follower.reference(applied, 0.0, object_yaw_rad=math.pi / 2, level_height_m=0.75)
    # the object faces world +y: a world +y velocity is +x in its heading frame
    assert ref.vel_xy_object_mps == pytest.approx([6.0 / DAMPING, 0.0], abs=1e-9)


def test_yaw_and_vertical_channels_and_the_height_range():
    weight = np.array([0.0, 0.0, _weight_N()])
    follower = _partner(yaw_inertia_kgm2=2.0, yaw_damping_Nmsprad=10.0)
    for _ in range(4000):  # 20 s = 100 time constants J / D_yaw
        ref = follower.reference(weight, -3.0, object_yaw_rad=0.0, level_height_m=0.75)
    assert ref.yaw_rate_radps == pytest.approx(3.0 / 10.0, rel=1e-9)  # torqued +3 N m by the object
    # the robot's end goes down: the partner brings its end level, first order with tau_level
    follower = _partner(level_time_constant_s=0.5)
    for _ in range(100):  # 0.5 s
        ref = follower.reference(weight, 0.0, 0.0, level_height_m=0.60)
    assert ref.end_height_m == pytest.approx(0.60 + 0.15 * (1.0 - DT / 0.5) ** 100, rel=1e-12)
    # the robot presses the partner's end down with 6 N beyond its weight share, the ends level at 0.75 m:
    # the admittance settles at vz = -6 / D, balanced by the levelling at h = 0.75 - tau_level * 6 / D
    follower = _partner(level_time_constant_s=0.5)
    press = weight + np.array([0.0, 0.0, 6.0])
    heights = [follower.reference(press, 0.0, 0.0, level_height_m=0.75).end_height_m for _ in range(int(20.0 / DT))]
    assert np.all(np.diff(heights) <= 1e-12) and heights[-1] == pytest.approx(0.75 - 0.5 * 6.0 / DAMPING, rel=1e-6)
    follower = _partner(end_height_range_m=(0.5, 0.9))
    for _ in range(int(5.0 / DT)):
        ref = follower.reference(weight, 0.0, 0.0, level_height_m=0.3)
    assert ref.end_height_m == 0.5 and follower.vel_world_mps[2] == 0.0  # held at the bottom of its reach


def test_sampled_parameters_are_seeded_and_in_range():
    params = FollowerParams()
    a = params.sampled(np.random.default_rng(7))
    b = params.sampled(np.random.default_rng(7))
    assert a == b
    assert 12.0 <= a.mass_kg <= 18.0 and 50.0 <= a.damping_Nspm <= 70.0
    assert a.yaw_inertia_kgm2 == pytest.approx(2.0 * a.mass_kg / 15.0)
    assert a.yaw_damping_Nmsprad == pytest.approx(10.0 * a.damping_Nspm / 60.0)
    draws = {params.sampled(np.random.default_rng(s)).mass_kg for s in range(5)}
    assert len(draws) == 5


@pytest.mark.parametrize("kwargs, field", [({"mass_kg": 0.0}, "mass_kg"), ({"damping_Nspm": -1.0}, "damping_Nspm"),
                                           ({"end_height_range_m": (0.9, 0.5)}, "end_height_range_m")])
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FollowerParams(**kwargs)


def test_episode_config_partner_mode_is_checked():
    with pytest.raises(ValueError, match="partner_mode"):
        EpisodeConfig(partner_mode="dance")
    with pytest.raises(ValueError, match="object"):
        EpisodeConfig(scenario="stand", object=None, partner_mode="follower")


def test_real_lead_episode_the_partner_goes_where_the_robot_leads():
    """3 s, the robot (the WBC given the goal) leads straight at 0.4 m/s: the partner's end follows
    forward, the partner receives a force that pulls it forward, and the robot does not fall."""
    cfg = EpisodeConfig(controller="wbc", scenario="straight", object="box", seed=3, duration_s=3.0, suite="lead",
                        speed_mps=0.4, randomize=True, partner_mode="follower", state="true")
    sim = EpisodeSim(cfg)
    x0 = float(sim.object_state().pos_partner_end_world_m[0])
    result = sim.run()
    assert not result.fell, result.failure_reason
    assert 12.0 <= sim.follower.params.mass_kg <= 18.0
    log = result.log
    moved_m = float(log["partner_pos_world_m"][-1, 0] - x0)
    assert moved_m > 0.2  # ~0.4 m/s for ~1.5 s after the start-up ramp
    late = log["t_s"] > 2.0
    # the partner resists (force on the object backwards), so the force it receives pulls it forward
    assert np.mean(log["force_partner_xy_N"][late, 0]) < -3.0
    assert log["vel_ref_xy_world_mps"][late, 0] == pytest.approx(0.4, abs=1e-3)  # the goal (object yaw ~0)
