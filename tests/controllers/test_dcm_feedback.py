"""Capture-point feedback maths on hand-made states (dcm_feedback.py)."""

from __future__ import annotations

import numpy as np

from hybrid_cola.controllers.wbc.dcm_feedback import com_acceleration_xy, zmp_command_xy
from hybrid_cola.controllers.wbc.support_polygon import closest_point_in_polygon_xy

SQUARE = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.1], [0.0, 0.1]])  # CCW


def test_closest_point_inside_edge_and_corner():
    np.testing.assert_allclose(closest_point_in_polygon_xy([0.05, 0.02], SQUARE), [0.05, 0.02])
    np.testing.assert_allclose(closest_point_in_polygon_xy([0.05, -0.3], SQUARE), [0.05, 0.0])
    np.testing.assert_allclose(closest_point_in_polygon_xy([0.3, 0.4], SQUARE), [0.1, 0.1])


def test_zmp_command_on_the_plan_is_the_plans_zmp():
    w = 4.0
    # on the plan: zmp = c_ref - ddc_ref / w^2 = 0.05 - 0.16 / 16 = 0.04
    zmp = zmp_command_xy([0.05, 0.05, 0.7], [0.1, 0.0, 0.0], [0.05, 0.05, 0.7], [0.1, 0.0, 0.0], [0.16, 0.0, 0.0],
                         w, 2.0, SQUARE)
    np.testing.assert_allclose(zmp, [0.04, 0.05])


def test_zmp_command_moves_with_the_dcm_error_and_is_clipped():
    w = 4.0
    # DCM 1 cm ahead of the plan's (velocity 0.04 m/s faster / 4): zmp 2 x 1 cm ahead of the plan's 5 cm
    zmp = zmp_command_xy([0.05, 0.05, 0.7], [0.04, 0.0, 0.0], [0.05, 0.05, 0.7], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                         w, 2.0, SQUARE)
    np.testing.assert_allclose(zmp, [0.07, 0.05])
    # 10 cm ahead: 25 cm asked, clipped to the polygon's front edge
    zmp = zmp_command_xy([0.05, 0.05, 0.7], [0.4, 0.0, 0.0], [0.05, 0.05, 0.7], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                         w, 2.0, SQUARE)
    np.testing.assert_allclose(zmp, [0.1, 0.05])
    # the CoM accelerates away from the ZMP: w^2 (c - zmp) = 16 x (0.05 - 0.1) = -0.8 m/s^2
    np.testing.assert_allclose(com_acceleration_xy([0.05, 0.05, 0.7], zmp, w), [-0.8, 0.0])


def test_dcm_error_decays_at_omega_k_minus_one():
    # LIPM with the feedback, ZMP never clipped: xi' = w (xi - zmp) = -w (k - 1) (xi - xi_ref)
    w, k, dt = 3.0, 2.0, 1e-4
    big = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0]])
    c, v = np.array([0.02, 0.0, 0.7]), np.zeros(3)
    for _ in range(int(0.5 / dt)):
        zmp = zmp_command_xy(c, v, [0.0, 0.0, 0.7], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], w, k, big)
        a = com_acceleration_xy(c, zmp, w)
        v[:2] += dt * a
        c[:2] += dt * v[:2]
    xi = c[0] + v[0] / w
    np.testing.assert_allclose(xi, 0.02 * np.exp(-w * (k - 1) * 0.5), rtol=1e-3)


def test_a_known_steady_force_keeps_the_leaned_com_at_rest():
    # 35 kg pushed by 35 N forward (1 m/s^2): the CoM leaned 1/16 m back stays at rest, its ZMP
    # on the polygon's centre line (c_ref + a / w^2), not clipped
    w, a_ext = 4.0, np.array([1.0, 0.0])
    c_ref = np.array([0.05 - 1.0 / 16.0, 0.05, 0.7])
    zmp = zmp_command_xy(c_ref, np.zeros(3), c_ref, np.zeros(3), np.zeros(3), w, 3.0,
                         np.array([[-0.1, -0.1], [0.2, -0.1], [0.2, 0.2], [-0.1, 0.2]]), a_ext)
    np.testing.assert_allclose(zmp, [0.05, 0.05])
    np.testing.assert_allclose(com_acceleration_xy(c_ref, zmp, w, a_ext), [0.0, 0.0], atol=1e-12)
