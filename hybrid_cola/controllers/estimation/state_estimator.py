"""The robot's state from its sensors: orientation from the IMU, pelvis position and velocity from the
IMU and leg kinematics (`base_kf`), foot contact from the schedule and the joint torques (`contact`).

Per control tick, `StateEstimator.update(readings, planned_support)`:
1. R_world_base = the IMU's orientation; predict the KF with a = R f_imu + g over the tick;
2. the feet relative to the pelvis (position, velocity `omega x r + J qd`) from the encoders and gyro;
3. the foot forces: a generalised-momentum observer on the estimated state and the applied motor
   torques, its leg rows solved for each foot's wrench; contact = `ContactDetector` on them;
4. correct the KF with both feet, trusted by their contact.
The estimate is what the WBC, the force observers and the learned controllers act on; the simulator's
true state is for the metrics and the fall checks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from hybrid_cola.controllers.base import Proprioception
from hybrid_cola.controllers.estimation.base_kf import GRAVITY_WORLD_MPS2, P_SLICE, V_SLICE, BaseKFConfig, BaseStateKF
from hybrid_cola.controllers.estimation.contact import ContactDetector, ContactDetectorConfig, foot_forces_from_leg_residual
from hybrid_cola.controllers.estimation.readings import SensorReadings
from hybrid_cola.controllers.force_estimation import MomentumObserver, pin_state
from hybrid_cola.robots.g1 import BASE_NV, NUM_JOINTS, SIDES
from hybrid_cola.robots.models import JOINT_DAMPING_NMS_PER_RAD, pinocchio_model, quat_wxyz_to_matrix

LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")


@dataclass(frozen=True)
class StateEstimatorConfig:
    """kf: the pelvis filter's noises. contact: the contact thresholds. foot_roll_lever_m: a stance
    foot turning at omega (rad/s, its angular velocity from the kinematics and the gyro) rolls on an
    edge, and its sole frame then moves at about omega times this lever: that speed is added to the
    foot's zero-velocity noise (0: not). observer_gain_per_s: the foot
    force observer's bandwidth K_o (1/s; K_o dt < 1). joint_damping_Nms_per_rad: the motors' viscous
    friction, removed from the applied torques. dt_s: the observer's step at the reset (it only
    records the momentum there)."""

    kf: BaseKFConfig = field(default_factory=BaseKFConfig)
    contact: ContactDetectorConfig = field(default_factory=ContactDetectorConfig)
    foot_roll_lever_m: float = 0.0
    observer_gain_per_s: float = 60.0
    joint_damping_Nms_per_rad: float = JOINT_DAMPING_NMS_PER_RAD
    dt_s: float = 0.01

    def __post_init__(self) -> None:
        if not (self.dt_s > 0.0 and 0.0 < self.observer_gain_per_s * self.dt_s < 1.0):
            raise ValueError("StateEstimatorConfig: need dt_s > 0 and 0 < observer_gain_per_s * dt_s < 1")
        if not (np.isfinite(self.foot_roll_lever_m) and self.foot_roll_lever_m >= 0.0):
            raise ValueError(f"StateEstimatorConfig.foot_roll_lever_m must be finite and >= 0, got {self.foot_roll_lever_m!r}")


@dataclass(frozen=True)
class EstimatedState:
    """The estimate at t_s. p_world_base_m, v_world_base_mps: (3,) pelvis position and velocity (the
    filter's world frame); quat_world_base_wxyz: (4,); gyro_base_radps: (3,); foot_force_N: side ->
    estimated normal force; contact: side -> in contact; foot_pos_world_m: side -> (3,)."""

    t_s: float
    p_world_base_m: np.ndarray
    v_world_base_mps: np.ndarray
    quat_world_base_wxyz: np.ndarray
    gyro_base_radps: np.ndarray
    foot_force_N: dict[str, float]
    contact: dict[str, bool]
    foot_pos_world_m: dict[str, np.ndarray]

    def pin_state(self, joint_pos_rad: np.ndarray, joint_vel_radps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio (q (36,), v (35,)): base velocity in the base frame, the gyro as its angular part."""
        return pin_state(self.p_world_base_m, self.quat_world_base_wxyz, self.v_world_base_mps, self.gyro_base_radps,
                         joint_pos_rad, joint_vel_radps)


class StateEstimator:
    """See the module docstring. `reset(readings, p_world_base_m)` at the start (a known pose)."""

    def __init__(self, cfg: StateEstimatorConfig = StateEstimatorConfig(), model=None):
        self.cfg = cfg
        self.model = model if model is not None else pinocchio_model()[0]
        self._kin_data = self.model.createData()
        self.foot_frame_ids = {s: self.model.getFrameId(f"{s}_foot") for s in SIDES}
        self.leg_v_idx = {s: np.array([self.model.idx_vs[self.model.getJointId(f"{s}_{j}_joint")] for j in LEG_JOINTS])
                          for s in SIDES}
        self.kf = BaseStateKF(cfg.kf)
        self.detector = ContactDetector(cfg.contact)
        self.observer = MomentumObserver(self.model, cfg.observer_gain_per_s)
        self._tau = np.zeros(self.model.nv)
        self.last_foot_angvel_radps = {s: np.zeros(3) for s in SIDES}
        self._t_prev_s: float | None = None
        self.last: EstimatedState | None = None

    def feet_relative(self, joint_pos_rad: np.ndarray, joint_vel_radps: np.ndarray,
                      gyro_base_radps: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Each foot's position (3,) and velocity (3,) relative to the pelvis, pelvis axes (the
        feet's angular velocities, pelvis axes, are left in `last_foot_angvel_radps`)."""
        m, d = self.model, self._kin_data
        q = np.concatenate([np.zeros(3), [0.0, 0.0, 0.0, 1.0], joint_pos_rad])
        v = np.concatenate([np.zeros(3), gyro_base_radps, joint_vel_radps])
        pin.forwardKinematics(m, d, q, v)
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        r, vel = {}, {}
        for s, fid in self.foot_frame_ids.items():
            r[s] = np.array(pin.updateFramePlacement(m, d, fid).translation)
            twist = pin.getFrameVelocity(m, d, fid, world)
            vel[s] = np.array(twist.linear)
            self.last_foot_angvel_radps[s] = np.array(twist.angular)
        return r, vel

    def reset(self, readings: SensorReadings, p_world_base_m: np.ndarray,
              v_world_base_mps: np.ndarray | None = None) -> EstimatedState:
        """Start from a known pelvis position (3,) (and velocity, default zero), both feet down."""
        R = quat_wxyz_to_matrix(readings.imu.quat_world_imu_wxyz)
        r, _ = self.feet_relative(readings.joint_pos_rad, readings.joint_vel_radps, readings.imu.gyro_imu_radps)
        p = np.asarray(p_world_base_m, dtype=float)
        v = np.zeros(3) if v_world_base_mps is None else np.asarray(v_world_base_mps, dtype=float)
        self.kf.reset(p, v, {s: p + R @ r[s] for s in SIDES})
        self.detector.reset()
        self.observer.reset()
        self._foot_forces_N(readings, self.cfg.dt_s)  # the observer's first step only records the momentum
        self._t_prev_s = float(readings.t_s)
        self.last = self._state(readings, {s: 0.0 for s in SIDES})
        return self.last

    def update(self, readings: SensorReadings, planned_support: dict[str, bool] | None = None) -> EstimatedState:
        """One tick (see the module docstring); planned_support: side -> the gait schedule's support."""
        if self._t_prev_s is None:
            raise RuntimeError("StateEstimator.update before reset")
        t = float(readings.t_s)
        dt = max(t - self._t_prev_s, 0.0)  # 0: the readings of the reset (or a repeated time) again
        self._t_prev_s = t
        imu = readings.imu
        R = quat_wxyz_to_matrix(imu.quat_world_imu_wxyz)
        trust = {s: 1.0 if c else 0.0 for s, c in self.detector.contact.items()}
        if dt > 0.0:
            self.kf.predict(R @ imu.accel_imu_mps2 + GRAVITY_WORLD_MPS2, dt, trust)
        force_N = self._foot_forces_N(readings, dt)
        contact = self.detector.update(force_N, planned_support)
        r, vel = self.feet_relative(readings.joint_pos_rad, readings.joint_vel_radps, imu.gyro_imu_radps)
        lever = self.cfg.foot_roll_lever_m
        rolling = None if lever == 0.0 else {s: lever * float(np.linalg.norm(self.last_foot_angvel_radps[s])) for s in SIDES}
        self.kf.correct(R, r, vel, {s: 1.0 if contact[s] else 0.0 for s in SIDES}, rolling)
        self.last = self._state(readings, force_N)
        return self.last

    def _foot_forces_N(self, readings: SensorReadings, dt_s: float) -> dict[str, float]:
        """Normal force on each foot (N) from the momentum observer's leg rows, at the prior estimate."""
        m, imu = self.model, readings.imu
        q, v = pin_state(self.kf.x[P_SLICE], imu.quat_world_imu_wxyz, self.kf.x[V_SLICE], imu.gyro_imu_radps,
                         readings.joint_pos_rad, readings.joint_vel_radps)
        tau = self._tau
        tau[BASE_NV:] = readings.joint_torque_applied_Nm - self.cfg.joint_damping_Nms_per_rad * readings.joint_vel_radps
        residual = self.observer.update(q, v, tau, dt_s)
        d = self.observer.data  # computeCoriolisMatrix left the joint Jacobians of q here
        world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        J_leg, tau_leg = {}, {}
        for s, fid in self.foot_frame_ids.items():
            pin.updateFramePlacement(m, d, fid)
            J_leg[s] = pin.getFrameJacobian(m, d, fid, world)[:, self.leg_v_idx[s]]
            tau_leg[s] = residual[self.leg_v_idx[s]]
        wrench = foot_forces_from_leg_residual(J_leg, tau_leg)
        return {s: float(wrench[s][2]) for s in SIDES}

    def _state(self, readings: SensorReadings, force_N: dict[str, float]) -> EstimatedState:
        return EstimatedState(
            t_s=float(readings.t_s), p_world_base_m=self.kf.p_world_base_m, v_world_base_mps=self.kf.v_world_base_mps,
            quat_world_base_wxyz=np.array(readings.imu.quat_world_imu_wxyz, dtype=float),
            gyro_base_radps=np.array(readings.imu.gyro_imu_radps, dtype=float), foot_force_N=dict(force_N),
            contact=dict(self.detector.contact), foot_pos_world_m={s: self.kf.p_world_foot_m(s) for s in SIDES})


def proprioception_from(readings: SensorReadings, estimate: EstimatedState, joint_target_rad: np.ndarray,
                        joint_torque_Nm: np.ndarray) -> Proprioception:
    """The `Proprioception` a controller sees: the sensors' readings, the pelvis from the estimate.

    joint_target_rad, joint_torque_Nm: (29,) the WBC's previous targets and commanded torques.
    """
    R = quat_wxyz_to_matrix(estimate.quat_world_base_wxyz)
    assert readings.joint_pos_rad.shape == (NUM_JOINTS,)
    return Proprioception(
        t_s=float(readings.t_s), joint_pos_rad=readings.joint_pos_rad, joint_vel_radps=readings.joint_vel_radps,
        quat_world_root_wxyz=estimate.quat_world_base_wxyz, gyro_root_radps=estimate.gyro_base_radps,
        gravity_root=-R[2], joint_target_rad=joint_target_rad, joint_torque_Nm=joint_torque_Nm,
        joint_torque_applied_Nm=readings.joint_torque_applied_Nm,
        base_pos_world_m=estimate.p_world_base_m, base_lin_vel_world_mps=estimate.v_world_base_mps,
    )
