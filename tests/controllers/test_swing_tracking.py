"""The landing tracking of the swing in progress (`controllers/wbc/swing_tracking.py`) on hand-made
swings: the LIPM prediction, the blend over the swing, the hold before touchdown, the feet kept apart."""

import math
from dataclasses import replace

import numpy as np
import pytest

from hybrid_cola.controllers.wbc.config import WalkConfig
from hybrid_cola.controllers.wbc.swing_tracking import SwingLandingTracker, predicted_touchdown_error_xy, smoothstep


def _planar(x: float, y: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, 3] = x, y
    return T


def _plain(**overrides) -> WalkConfig:
    """Gain 1, no dead-band, no length limit, no filter, unless overridden."""
    return replace(WalkConfig(), **{"swing_track_gain": 1.0, "swing_track_deadband_m": 0.0, "swing_track_max_m": 1.0,
                                    "swing_track_filter_s": 0.0, **overrides})


STANCE_RIGHT = _planar(0.0, -0.1)
LANDING_LEFT = _planar(0.2, 0.1)  # 0.2 m sideways of the stance foot


def test_predicted_error_grows_with_the_pendulum():
    omega = 3.0
    np.testing.assert_allclose(predicted_touchdown_error_xy([0.02, -0.01], omega, 0.2), np.array([0.02, -0.01]) * math.exp(0.6))
    np.testing.assert_allclose(predicted_touchdown_error_xy([0.02, 0.0], omega, -0.1), [0.02, 0.0])  # past touchdown: now


def test_smoothstep_values():
    assert smoothstep(-1.0) == 0.0 and smoothstep(2.0) == 1.0
    assert smoothstep(0.5) == pytest.approx(0.5)
    assert smoothstep(0.25) == pytest.approx(3 * 0.0625 - 2 * 0.015625)


def test_offset_is_the_gain_times_the_prediction_blended_in_over_the_swing():
    wc = _plain()
    tracker = SwingLandingTracker(wc)
    omega, t0, t1, dt = 3.0, 1.0, 1.4, 0.01
    error = np.array([0.01, 0.02])
    # a quarter into the swing: remaining 0.3 s, blend smoothstep(0.25) = 0.15625
    offset, rate = tracker.update(1.1, t0, t1, error, omega, STANCE_RIGHT, LANDING_LEFT, True, dt)
    expected = error * math.exp(omega * 0.3) * 0.15625
    np.testing.assert_allclose(offset, expected, atol=1e-12)
    np.testing.assert_allclose(rate, expected / dt, atol=1e-9)  # from zero at the swing's start
    # the next tick with the same error: the prediction shrinks, the blend grows
    offset2, rate2 = tracker.update(1.11, t0, t1, error, omega, STANCE_RIGHT, LANDING_LEFT, True, dt)
    expected2 = error * math.exp(omega * 0.29) * smoothstep(0.275)
    np.testing.assert_allclose(offset2, expected2, atol=1e-12)
    np.testing.assert_allclose(rate2, (expected2 - expected) / dt, atol=1e-9)


def test_held_before_touchdown_and_restarted_by_the_next_swing():
    wc = _plain(swing_track_freeze_s=0.05)
    tracker = SwingLandingTracker(wc)
    omega, t0, t1, dt = 3.0, 1.0, 1.4, 0.01
    tracker.update(1.34, t0, t1, np.array([0.0, 0.02]), omega, STANCE_RIGHT, LANDING_LEFT, True, dt)
    target = np.array([0.0, 0.02]) * math.exp(omega * 0.06)
    # inside the last 50 ms a new error no longer moves the target, only the blend runs out
    offset, _ = tracker.update(1.37, t0, t1, np.array([0.0, 0.5]), omega, STANCE_RIGHT, LANDING_LEFT, True, dt)
    np.testing.assert_allclose(offset, target * smoothstep(0.925), atol=1e-12)
    # a new swing starts from zero
    offset, rate = tracker.update(1.45, 1.45, 1.85, np.zeros(2), omega, LANDING_LEFT, STANCE_RIGHT, False, dt)
    np.testing.assert_array_equal(offset, np.zeros(2))
    np.testing.assert_array_equal(rate, np.zeros(2))


def test_dead_band_limit_and_feet_kept_apart():
    wc = _plain(swing_track_deadband_m=0.03, swing_track_max_m=0.15, min_feet_spacing_m=0.17)
    omega, t0, t1, dt = 3.0, 1.0, 1.4, 0.01
    at_touchdown = 1.4 - wc.swing_track_freeze_s - 1e-6  # prediction = the error itself, blend ~1
    small = SwingLandingTracker(wc).update(at_touchdown, t0, t1, np.array([0.02, 0.0]), omega, STANCE_RIGHT,
                                           LANDING_LEFT, True, dt)[0]
    np.testing.assert_array_equal(small, np.zeros(2))  # inside the dead-band
    big = SwingLandingTracker(wc).update(at_touchdown, t0, t1, np.array([0.5, 0.0]), omega, STANCE_RIGHT,
                                         LANDING_LEFT, True, dt)[0]
    assert np.linalg.norm(big) == pytest.approx(0.15 * smoothstep((at_touchdown - t0) / 0.4), rel=1e-6)
    # an error towards the stance foot: the left landing may come in by 0.2 - 0.17 = 0.03 m only
    inward = SwingLandingTracker(wc).update(at_touchdown, t0, t1, np.array([0.0, -0.5]), omega, STANCE_RIGHT,
                                            LANDING_LEFT, True, dt)[0]
    blend = smoothstep((at_touchdown - t0) / 0.4)
    assert inward[1] == pytest.approx(-0.03 * blend, rel=1e-6)


def test_invalid_config_is_refused():
    with pytest.raises(ValueError, match="swing_track_gain"):
        WalkConfig(swing_track_gain=-1.0)
    with pytest.raises(ValueError, match="swing_track_freeze_s"):
        WalkConfig(swing_track_freeze_s=float("nan"))


def test_the_landing_offset_is_low_pass_filtered():
    wc = _plain(swing_track_filter_s=0.09)
    tracker = SwingLandingTracker(wc)
    omega, t0, t1, dt = 3.0, 1.0, 1.4, 0.01
    error = np.array([0.0, 0.02])
    raw1 = error * math.exp(omega * 0.2)
    offset, _ = tracker.update(1.2, t0, t1, error, omega, STANCE_RIGHT, LANDING_LEFT, True, dt)
    np.testing.assert_allclose(offset, 0.1 * raw1 * smoothstep(0.5), atol=1e-12)  # alpha = 0.01 / (0.09 + 0.01)
    raw2 = error * math.exp(omega * 0.19)
    offset, _ = tracker.update(1.21, t0, t1, error, omega, STANCE_RIGHT, LANDING_LEFT, True, dt)
    np.testing.assert_allclose(offset, (0.1 * raw1 + 0.1 * (raw2 - 0.1 * raw1)) * smoothstep(0.525), atol=1e-12)


def test_walk_reference_moves_the_swing_foot_towards_the_capture_point_error():
    from hybrid_cola.controllers.wbc.controller import QPWholeBodyController
    from hybrid_cola.controllers.wbc.support_polygon import lipm_omega_per_s

    wr = QPWholeBodyController().walk
    omega = lipm_omega_per_s(wr.cfg.walk.com_height_m)
    dt, lateral_error_m = 0.01, 0.05
    shifts = []
    for _ in range(150):
        traj, t_next = wr.trajectory, wr.t_s + dt
        single = not traj.support_is_both(t_next)
        dcm = np.asarray(traj.get_p_world_DCM(t_next, omega), dtype=float) + (np.array([0.0, lateral_error_m]) if single else 0.0)
        targets = wr.advance(dt, 0.2, 0.0, 0.0, dcm_world_xy=dcm)
        if single and not targets.support_left:  # the left foot swings: its target vs the plan's
            traj = wr.trajectory
            plan_y = float(np.array(traj.get_T_world_left(wr.t_s))[1, 3])
            shifts.append(float(targets.T_world_left[1, 3]) - plan_y)
            np.testing.assert_allclose(np.array(wr.tasks.left_foot_task.T_world_frame), targets.T_world_left)
    assert shifts, "no left swing in 1.5 s of walking"
    assert max(shifts) > 0.02  # towards the error (+y), a few cm by touchdown
    assert min(shifts) >= 0.0
