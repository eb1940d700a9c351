"""Reward terms and observation histories on hand-made values."""

from __future__ import annotations

import numpy as np
import pytest

from hybrid_cola.learning import observations as obs
from hybrid_cola.learning import rewards as rw


def test_tracking_kernels_hand_computed():
    # |dv| = 0.25 = sigma -> exp(-1)
    assert rw.lin_vel_tracking(np.array([0.3, 0.0]), np.array([0.3, 0.25]), 0.25) == pytest.approx(np.exp(-1.0))
    assert rw.lin_vel_tracking(np.zeros(2), np.zeros(2), 0.25) == 1.0
    assert rw.yaw_rate_tracking(0.1, 0.6, 0.5) == pytest.approx(np.exp(-1.0))


def test_penalty_magnitudes_hand_computed():
    assert rw.object_vertical_velocity(-0.2) == pytest.approx(0.2)
    assert rw.end_height_difference(0.80, 0.75) == pytest.approx(0.05)
    assert rw.partner_force(np.array([3.0, -4.0])) == pytest.approx(5.0)
    assert rw.action_rate(np.array([1.0, 2.0]), np.array([0.0, 4.0])) == pytest.approx(5.0)
    assert rw.torques(np.array([3.0, 4.0])) == pytest.approx(25.0)
    # range [-1, 1], margin 0.5 -> soft range [-0.5, 0.5]; q = 0.7 is 0.2 outside, -0.6 is 0.1 outside
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    assert rw.joint_limits(np.array([0.7, -0.6, 0.0]), lo, hi, 0.5) == pytest.approx(0.3)


def test_total_reward_weights_and_signs():
    w = rw.RewardWeights()
    x = rw.RewardInputs(
        vel_robot_xy_mps=np.array([0.3, 0.0]), vel_ref_xy_mps=np.array([0.3, 0.0]), yaw_rate_robot_radps=0.0,
        yaw_rate_ref_radps=0.0, vel_object_z_mps=0.1, height_partner_end_m=0.8, height_robot_end_m=0.78,
        force_partner_xy_N=np.array([6.0, 8.0]), action=np.zeros(33), previous_action=np.zeros(33),
        joint_pos_rad=np.zeros(29), joint_lower_rad=-np.ones(29), joint_upper_rad=np.ones(29),
        joint_torque_Nm=np.zeros(29), terminated=True,
    )
    total, terms = rw.total_reward(x, w)
    expected = 1.0 + 1.0 - 0.05 * 0.1 - 10.0 * 0.02 - 0.002 * 10.0 - 10.0
    assert total == pytest.approx(expected)
    assert terms["partner_force"] == pytest.approx(-0.02)
    assert terms["termination"] == pytest.approx(-10.0)


def test_bad_weights_are_rejected():
    with pytest.raises(ValueError, match="partner_force"):
        rw.RewardWeights(partner_force=-1.0)


def test_history_order_and_reset():
    h = obs.History(frame_dim=2, length=3)
    h.reset(np.array([1.0, 1.0]))
    np.testing.assert_array_equal(h.flat(), [1, 1, 1, 1, 1, 1])
    h.push(np.array([2.0, 2.0]))
    h.push(np.array([3.0, 3.0]))
    np.testing.assert_array_equal(h.flat(), [1, 1, 2, 2, 3, 3])  # oldest first, newest last
    h.push(np.array([4.0, 4.0]))
    np.testing.assert_array_equal(h.flat(), [2, 2, 3, 3, 4, 4])
    with pytest.raises(ValueError, match="shape"):
        h.push(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        h.push(np.array([np.nan, 0.0]))


def test_frames_shapes_and_heading_frame():
    f = obs.proprio_frame(np.zeros(29), np.zeros(29), np.array([0, 0, -1.0]), np.zeros(3), np.zeros(33), np.zeros(4),
                          np.arange(6.0))
    assert f.shape == (obs.PROPRIO_FRAME_DIM,) == (107,)
    np.testing.assert_array_equal(f[-6:], np.arange(6.0))  # the hand forces close the frame
    with pytest.raises(ValueError, match="expected a \\(29,\\) part"):
        obs.proprio_frame(np.zeros(28), np.zeros(29), np.zeros(3), np.zeros(3), np.zeros(33), np.zeros(4), np.zeros(6))
    # hand forces into the heading frame: robot facing +y, a 10 N pull along world +y on the left hand is +x ahead
    wrench = {"left": np.array([0.0, 10.0, -5.0, 0, 0, 0]), "right": np.array([3.0, 0.0, 0.0, 0, 0, 0])}
    np.testing.assert_allclose(obs.hand_force_heading(wrench, np.pi / 2), [10.0, 0.0, -5.0, 0.0, -3.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(obs.hand_force_heading(None, 0.3), np.zeros(6))
    # robot at (1, 0) facing +y (yaw pi/2); object at (1, 2): 2 m straight ahead -> (2, 0, 0) in heading frame
    p = obs.privileged_frame(np.array([1.0, 2.0, 0.7]), np.array([0.0, 0.5, 0.0]), np.eye(3), np.zeros(3), 5.0,
                             np.array([0.3, 0.0, 0.0, 0.75]), np.array([1.0, 0.0, 0.7]), np.pi / 2,
                             np.array([0.0, 4.0, 30.0]))
    assert p.shape == (obs.PRIVILEGED_FRAME_DIM,) == (22,)
    np.testing.assert_allclose(p[-2:], [4.0, 0.0], atol=1e-6)  # the partner pulls forward (world +y = ahead)
    np.testing.assert_allclose(p[:3], [2.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(p[3:6], [0.5, 0.0, 0.0], atol=1e-6)  # moving forward in the heading frame
    np.testing.assert_allclose(p[6:9], [0.0, -1.0, 0.0], atol=1e-6)  # object x axis = world x = heading -y
    assert p[15] == pytest.approx(5.0)
