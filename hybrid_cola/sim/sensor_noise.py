"""Sensor models of a real G1: noise, bias, quantisation and latency on `SensorReadings`.

`SensorNoise.corrupt` turns the simulator's exact readings into what the robot's IMU and joint
encoders report; `SensorDelay` delays them by a whole number of physics steps. Per tick:

    measured = delay.push(noise.corrupt(true_readings))

The defaults of `SensorNoiseConfig` and their sources are in its docstring and in
docs/sensor-models.md. `NOISELESS` (also `SensorNoiseConfig.NOISELESS`) switches every model off:
`corrupt` then returns copies bit-equal to its input and `SensorDelay(0)` returns its input.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from hybrid_cola.controllers.estimation.readings import ImuReading, SensorReadings
from hybrid_cola.types import PHYSICS_DT_S
from hybrid_cola.validation import is_finite_nonnegative, is_int

JOINT_POS_RESOLUTION_14BIT_RAD = 2.0 * math.pi / 2 ** 14  # 3.835e-4 rad, one step of a 14-bit encoder


@dataclass(frozen=True)
class SensorNoiseConfig:
    """Noise, bias, quantisation and latency of the G1's IMU and joint encoders (all >= 0).

    Standard deviations are per sample (one `SensorNoise.corrupt` call) unless said otherwise.
    Unitree publishes no noise figures for the G1's IMU (its model is not named in the public
    documentation) nor the bit count of its joint encoders; the IMU defaults are those of the
    6-axis MEMS parts used in legged robots (Bosch BMI088 class), the encoder defaults those of a
    14-bit magnetic absolute encoder. "datasheet" marks a value read off a part's datasheet,
    "chosen" a value picked here.

    gyro_noise_radps = 0.004: white gyro noise. BMI088 rate noise density 0.014 deg/s/sqrt(Hz)
        (datasheet) over a 230 Hz output bandwidth (chosen) = 0.21 deg/s = 0.0037 rad/s, rounded up.
    gyro_bias_radps = 0.003: std of a constant per-axis gyro bias drawn once per episode (chosen:
        the residual after the at-rest gyro calibration at power-up; the uncalibrated zero-rate
        offset of the BMI088 is +-1 deg/s = 0.017 rad/s, datasheet).
    accel_noise_mps2 = 0.03: white accelerometer noise. A noise density of about 0.17 mg/sqrt(Hz)
        (BMI088 class, datasheet) over 230 Hz = 2.6 mg = 0.026 m/s^2, rounded up for vibration (chosen).
    accel_bias_mps2 = 0.03: std of a constant per-axis accelerometer bias drawn once per episode
        (chosen: about 3 mg left after calibration; the uncalibrated zero-g offset of the class is
        +-20 mg = 0.2 m/s^2, datasheet).
    imu_tilt_noise_rad = 0.005: std of the roll and pitch error of the IMU's orientation output (0.29 deg;
        chosen, within the 0.2-0.5 deg static roll/pitch accuracy MEMS attitude filters are sold with).
    imu_tilt_correlation_s = 2.0: that error's correlation time (a first-order Gauss-Markov process:
        an attitude filter's error is its gyro bias and the accelerations it takes for gravity,
        corrected over its own time constant, not white; chosen); 0: white per sample.
    imu_yaw_drift_radps_per_sqrt_s = 0.001: random walk of the orientation output's yaw (the IMU's
        filter has no magnetometer), std 0.001 * sqrt(t_s) rad after t_s seconds (chosen: 4 x the
        angle random walk of the BMI088 gyro, 0.014 deg/sqrt(s) = 2.4e-4 rad/sqrt(s) from its noise
        density, to cover the in-run bias the filter integrates; 5.5 mrad after 30 s).
    joint_pos_resolution_rad = 2 pi / 2**14 = 3.835e-4 rad: the encoder's quantisation step, 0: none
        (the resolution of a 14-bit absolute magnetic encoder on the joint output, e.g. AS5047P /
        MA730 class, datasheet; the bit count of the G1's own encoders is not published, chosen).
    joint_pos_noise_rad = 1e-4: white encoder angle noise before quantisation (chosen, under one step).
    joint_vel_noise_radps = 0.015: white joint velocity noise (chosen: the motor driver's filtered
        difference of encoder angles).
    joint_torque_noise_Nm = 0.2: white noise of the joint torque the motor driver reports from the
        motor currents (chosen; 0.15 % of the knee's 139 N m peak).
    latency_steps = 1: the delay of every reading in physics steps of `PHYSICS_DT_S` (5 ms; chosen:
        Unitree's low-level state reaches the controller over DDS at 500 Hz, a few ms old, and the
        IMU's filter adds its group delay; one step is the nearest whole number of physics steps).
    """

    gyro_noise_radps: float = 0.004
    gyro_bias_radps: float = 0.003
    accel_noise_mps2: float = 0.03
    accel_bias_mps2: float = 0.03
    imu_tilt_noise_rad: float = 0.005
    imu_tilt_correlation_s: float = 2.0
    imu_yaw_drift_radps_per_sqrt_s: float = 0.001
    joint_pos_resolution_rad: float = JOINT_POS_RESOLUTION_14BIT_RAD
    joint_pos_noise_rad: float = 1e-4
    joint_vel_noise_radps: float = 0.015
    joint_torque_noise_Nm: float = 0.2
    latency_steps: int = 1

    NOISELESS: ClassVar[SensorNoiseConfig]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "latency_steps":
                if not (is_int(value) and value >= 0):
                    raise ValueError(f"SensorNoiseConfig.latency_steps must be an integer >= 0, got {value!r}")
            elif not is_finite_nonnegative(value):
                raise ValueError(f"SensorNoiseConfig.{f.name} must be a finite number >= 0, got {value!r}")

    @property
    def latency_s(self) -> float:
        """The delay of every reading (s)."""
        return self.latency_steps * PHYSICS_DT_S

    @property
    def is_noiseless(self) -> bool:
        """No noise, bias or quantisation (the latency may still be > 0)."""
        return all(getattr(self, f.name) == 0 for f in fields(self) if f.name not in ("latency_steps", "imu_tilt_correlation_s"))


NOISELESS = SensorNoiseConfig(**{f.name: 0 if f.name == "latency_steps" else 0.0 for f in fields(SensorNoiseConfig)})
SensorNoiseConfig.NOISELESS = NOISELESS

# Layout of the standard normals drawn per `corrupt` call: gyro (3), accel (3), tilt x / y (2),
# yaw increment (1), then per joint: angle, velocity, torque (3 x n_joints).
_GYRO, _ACCEL, _TILT, _YAW = slice(0, 3), slice(3, 6), slice(6, 8), 8
_N_IMU_DRAWS = 9


class SensorNoise:
    """The noise, bias and quantisation of `cfg` on one episode's readings.

    seed: the only source of randomness (its own `np.random.default_rng`, untouched by numpy's
    global state): the same seed gives the same biases and the same noise sequence. The
    per-episode biases are drawn here; the yaw drift starts at 0 at the first `corrupt` call and
    integrates over the difference of `t_s` between calls.
    """

    def __init__(self, cfg: SensorNoiseConfig, seed: int):
        if not is_int(seed):
            raise ValueError(f"SensorNoise seed must be an integer, got {seed!r}")
        self.cfg = cfg
        self.rng = np.random.default_rng(int(seed))
        self.noiseless = cfg.is_noiseless
        biases = self.rng.standard_normal(8)
        self.gyro_bias_radps = biases[:3] * cfg.gyro_bias_radps  # (3,), IMU frame, constant this episode
        self.accel_bias_mps2 = biases[3:6] * cfg.accel_bias_mps2  # (3,), IMU frame, constant this episode
        self.tilt_rad = biases[6:8] * cfg.imu_tilt_noise_rad  # (2,) world x, y: the stationary Gauss-Markov error
        self.yaw_drift_rad = 0.0
        self._last_t_s: float | None = None
        self._joint_scales: np.ndarray | None = None  # (3, n_joints) stds of angle, velocity, torque

    def _scales(self, n_joints: int) -> np.ndarray:
        if self._joint_scales is None or self._joint_scales.shape[1] != n_joints:
            c = self.cfg
            self._joint_scales = np.repeat([[c.joint_pos_noise_rad], [c.joint_vel_noise_radps],
                                            [c.joint_torque_noise_Nm]], n_joints, axis=1)
        return self._joint_scales

    def corrupt(self, true: SensorReadings) -> SensorReadings:
        """What the sensors report for the exact readings `true` (not modified); fresh float64 arrays.

        gyro and accel: + the episode's bias + white noise. Orientation: the true one rotated, in
        the world frame, by the roll / pitch error (Gauss-Markov, or white) and then by the accumulated yaw drift;
        renormalised, w >= 0. Joint angles: + white noise, then rounded to the nearest multiple of
        the resolution. Joint velocities and torques: + white noise.
        Raises ValueError when t_s is earlier than at the previous call.
        """
        t_s = float(true.t_s)
        dt_s = 0.0 if self._last_t_s is None else t_s - self._last_t_s
        if dt_s < 0.0:
            raise ValueError(f"SensorReadings.t_s must not decrease between corrupt calls: {t_s} after {self._last_t_s}")
        self._last_t_s = t_s
        imu = true.imu
        if self.noiseless:
            return SensorReadings(
                t_s=true.t_s,
                imu=ImuReading(quat_world_imu_wxyz=np.array(imu.quat_world_imu_wxyz, dtype=np.float64),
                               gyro_imu_radps=np.array(imu.gyro_imu_radps, dtype=np.float64),
                               accel_imu_mps2=np.array(imu.accel_imu_mps2, dtype=np.float64)),
                joint_pos_rad=np.array(true.joint_pos_rad, dtype=np.float64),
                joint_vel_radps=np.array(true.joint_vel_radps, dtype=np.float64),
                joint_torque_applied_Nm=np.array(true.joint_torque_applied_Nm, dtype=np.float64))

        c = self.cfg
        n_joints = len(true.joint_pos_rad)
        z = self.rng.standard_normal(_N_IMU_DRAWS + 3 * n_joints)
        gyro = np.asarray(imu.gyro_imu_radps, dtype=np.float64) + self.gyro_bias_radps + c.gyro_noise_radps * z[_GYRO]
        accel = np.asarray(imu.accel_imu_mps2, dtype=np.float64) + self.accel_bias_mps2 + c.accel_noise_mps2 * z[_ACCEL]
        self.yaw_drift_rad += c.imu_yaw_drift_radps_per_sqrt_s * math.sqrt(dt_s) * float(z[_YAW])
        if c.imu_tilt_correlation_s > 0.0:  # exact discretisation of the Gauss-Markov process over dt_s
            a = math.exp(-dt_s / c.imu_tilt_correlation_s)
            self.tilt_rad = a * self.tilt_rad + c.imu_tilt_noise_rad * math.sqrt(1.0 - a * a) * z[_TILT]
        else:
            self.tilt_rad = c.imu_tilt_noise_rad * z[_TILT]
        tilt_x, tilt_y = self.tilt_rad.tolist()
        quat = _perturbed_quat(np.asarray(imu.quat_world_imu_wxyz, dtype=np.float64), tilt_x, tilt_y,
                               self.yaw_drift_rad)

        joint_noise = self._scales(n_joints) * z[_N_IMU_DRAWS:].reshape(3, n_joints)
        pos = np.asarray(true.joint_pos_rad, dtype=np.float64) + joint_noise[0]
        step_rad = c.joint_pos_resolution_rad
        if step_rad > 0.0:
            pos = np.round(pos / step_rad) * step_rad
        vel = np.asarray(true.joint_vel_radps, dtype=np.float64) + joint_noise[1]
        tau = np.asarray(true.joint_torque_applied_Nm, dtype=np.float64) + joint_noise[2]
        return SensorReadings(
            t_s=true.t_s,
            imu=ImuReading(quat_world_imu_wxyz=quat, gyro_imu_radps=gyro, accel_imu_mps2=accel),
            joint_pos_rad=pos, joint_vel_radps=vel, joint_torque_applied_Nm=tau)


def _perturbed_quat(quat_wxyz: np.ndarray, tilt_x_rad: float, tilt_y_rad: float, yaw_rad: float) -> np.ndarray:
    """q_yaw * q_tilt * quat_wxyz, unit norm, w >= 0: (4,).

    q_tilt: the rotation by the vector (tilt_x_rad, tilt_y_rad, 0) (world frame); q_yaw: yaw_rad
    about world z.
    """
    angle = math.hypot(tilt_x_rad, tilt_y_rad)
    ct = math.cos(0.5 * angle)
    k = math.sin(0.5 * angle) / angle if angle > 0.0 else 0.5
    ax, ay = k * tilt_x_rad, k * tilt_y_rad
    cz, sz = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    # q_err = q_yaw * q_tilt (Hamilton), then q_err * quat
    ew, ex, ey, ez = cz * ct, cz * ax - sz * ay, cz * ay + sz * ax, sz * ct
    qw, qx, qy, qz = quat_wxyz.tolist()
    out = np.array([ew * qw - ex * qx - ey * qy - ez * qz,
                    ew * qx + ex * qw + ey * qz - ez * qy,
                    ew * qy - ex * qz + ey * qw + ez * qx,
                    ew * qz + ex * qy - ey * qx + ez * qw])
    norm = math.sqrt(float(out @ out))
    return out / (norm if out[0] >= 0.0 else -norm)


class SensorDelay:
    """A delay of `latency_steps` pushes: `push` returns the reading pushed `latency_steps` calls
    before (the first reading while fewer have been pushed). One push per physics step delays by
    latency_steps * PHYSICS_DT_S. latency_steps 0: `push` returns its input."""

    def __init__(self, latency_steps: int):
        if not (is_int(latency_steps) and latency_steps >= 0):
            raise ValueError(f"SensorDelay latency_steps must be an integer >= 0, got {latency_steps!r}")
        self.latency_steps = int(latency_steps)
        self._buffer: deque[SensorReadings] = deque(maxlen=self.latency_steps + 1)

    def push(self, reading: SensorReadings) -> SensorReadings:
        """Store `reading`; return the one of `latency_steps` pushes ago (or the oldest stored)."""
        self._buffer.append(reading)
        return self._buffer[0]

    def reset(self) -> None:
        """Forget every stored reading (a new episode)."""
        self._buffer.clear()
