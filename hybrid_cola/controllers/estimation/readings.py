"""What a real G1 senses, as one value per control tick: the IMU and the joint encoders.

The IMU sits at the pelvis origin, its axes the pelvis axes (`robots.models`, site "imu"). Every
array is a fresh float64 copy; the noise, bias and latency of `sim.sensor_noise` are already in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImuReading:
    """quat_world_imu_wxyz: (4,) orientation estimate of the IMU's own filter (world z up; its yaw
    drifts). gyro_imu_radps: (3,) angular velocity, IMU frame. accel_imu_mps2: (3,) specific force
    (acceleration minus gravity: +9.81 up when at rest), IMU frame."""

    quat_world_imu_wxyz: np.ndarray
    gyro_imu_radps: np.ndarray
    accel_imu_mps2: np.ndarray


@dataclass(frozen=True)
class SensorReadings:
    """The robot's measurements at time t_s.

    joint_pos_rad, joint_vel_radps: (29,) encoder angles and velocities, `robots.g1` joint order.
    joint_torque_applied_Nm: (29,) the motor torques (from the motor currents).
    """

    t_s: float
    imu: ImuReading
    joint_pos_rad: np.ndarray
    joint_vel_radps: np.ndarray
    joint_torque_applied_Nm: np.ndarray
