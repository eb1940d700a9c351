"""Capture-point (DCM) feedback on the CoM acceleration, with the ZMP held in the support polygon.

The walk plan gives a CoM trajectory c_ref(t) (with its velocity and acceleration); the LIPM of
natural frequency omega turns it into a ZMP reference zmp_ref = c_ref - ddc_ref / omega^2 and a
DCM reference xi_ref = c_ref + dc_ref / omega. The commanded ZMP pushes the measured DCM xi back
onto xi_ref:

    zmp_cmd = zmp_ref + k (xi - xi_ref),   clipped to the support polygon,
    ddc_cmd = omega^2 (c - zmp_cmd),

which is the LIPM's exact DCM dynamics dxi = omega (xi - zmp) turned into a first-order error
decay at the rate omega (k - 1) while the ZMP is inside the polygon. World frame, horizontal
plane, metres.
"""

from __future__ import annotations

import numpy as np

from hybrid_cola.controllers.wbc.support_polygon import closest_point_in_polygon_xy


def zmp_command_xy(com_m: np.ndarray, com_vel_mps: np.ndarray, com_ref_m: np.ndarray, com_ref_vel_mps: np.ndarray,
                   com_ref_acc_mps2: np.ndarray, omega_per_s: float, gain: float, hull_ccw: np.ndarray,
                   force_ext_per_mass_mps2: np.ndarray | None = None) -> np.ndarray:
    """zmp_cmd (2,) m: the LIPM ZMP of the reference plus `gain` x the DCM error, clipped to `hull_ccw`.

    force_ext_per_mass_mps2: a known horizontal external force over the robot's mass (2,): the
    LIPM with it is ddc = omega^2 (c - zmp) + F / m, so the reference's ZMP is
    c_ref - (ddc_ref - F / m) / omega^2 (a steady push moves the CoM, not the ZMP, off centre).
    """
    w = float(omega_per_s)
    a_ext = np.zeros(2) if force_ext_per_mass_mps2 is None else np.asarray(force_ext_per_mass_mps2, dtype=float)[:2]
    xi = np.asarray(com_m, dtype=float)[:2] + np.asarray(com_vel_mps, dtype=float)[:2] / w
    xi_ref = np.asarray(com_ref_m, dtype=float)[:2] + np.asarray(com_ref_vel_mps, dtype=float)[:2] / w
    zmp_ref = np.asarray(com_ref_m, dtype=float)[:2] - (np.asarray(com_ref_acc_mps2, dtype=float)[:2] - a_ext) / w**2
    return closest_point_in_polygon_xy(zmp_ref + gain * (xi - xi_ref), hull_ccw)


def com_acceleration_xy(com_m: np.ndarray, zmp_xy: np.ndarray, omega_per_s: float,
                        force_ext_per_mass_mps2: np.ndarray | None = None) -> np.ndarray:
    """LIPM CoM acceleration (2,) m/s^2 for a ZMP: omega^2 (c - zmp) (+ F / m, a known external force)."""
    acc = float(omega_per_s) ** 2 * (np.asarray(com_m, dtype=float)[:2] - np.asarray(zmp_xy, dtype=float))
    if force_ext_per_mass_mps2 is not None:
        acc = acc + np.asarray(force_ext_per_mass_mps2, dtype=float)[:2]
    return acc
