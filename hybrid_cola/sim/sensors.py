"""What the robot measures in the simulation: IMU and encoders, foot contact forces, wrist F/T.

`RobotSensors` reads them from the scene's `mjData` at the current physics step, as the
observations `controllers.base.Proprioception` / `WristFT` and the WBC's foot forces.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hybrid_cola.controllers.base import Proprioception, WristFT
from hybrid_cola.controllers.estimation.readings import ImuReading, SensorReadings
from hybrid_cola.controllers.wbc.controller import QPWholeBodyController
from hybrid_cola.mathutil import cross3
from hybrid_cola.robots.g1 import JOINT_QPOS, JOINT_QVEL, NUM_JOINTS, SIDES
from hybrid_cola.robots.models import quat_wxyz_to_matrix
from hybrid_cola.sim.scene import Scene


class RobotSensors:
    """The robot's sensors in `scene`.

    measure_hands: the wrist F/T sensors read a load (an object or a disturbance acts on the
    hands); without one they read zero.
    """

    def __init__(self, scene: Scene, wbc: QPWholeBodyController, measure_hands: bool):
        m = scene.model
        self.scene, self.wbc, self.measure_hands = scene, wbc, bool(measure_hands)
        self.foot_bodies = {s: m.body(f"{s}_ankle_roll_link").id for s in SIDES}
        # geom -> index in SIDES of the foot body it belongs to, -1 for the other geoms
        self._geom_foot = np.full(m.ngeom, -1, dtype=np.int64)
        for i, bid in enumerate(self.foot_bodies.values()):
            self._geom_foot[m.geom_bodyid == bid] = i
        self.imu_gyro_adr = int(m.sensor_adr[m.sensor("imu_gyro").id])
        self.imu_acc_adr = int(m.sensor_adr[m.sensor("imu_acc").id])
        self.hand_mass_kg = {s: float(m.body_subtreemass[b]) for s, b in zip(SIDES, scene.hand_body_ids)}
        self.ft_site_ids = tuple(m.site(f"{s}_ft").id for s in SIDES)
        # per side: (force adr, torque adr, F/T site, hand site, hand weight N (+ up))
        gravity_z_mps2 = float(m.opt.gravity[2])
        self._hands = tuple((s, int(fadr), int(tadr), ft, hand, self.hand_mass_kg[s] * gravity_z_mps2)
                            for s, fadr, tadr, ft, hand in zip(SIDES, scene.wrist_force_adr, scene.wrist_torque_adr,
                                                               self.ft_site_ids, scene.hand_site_ids))
        self._f6 = np.zeros(6)

    def foot_forces_N(self) -> dict[str, float]:
        """Normal contact force on each foot (N), side -> float."""
        m, d = self.scene.model, self.scene.data
        totals = [0.0] * len(SIDES)
        ncon = d.ncon
        if ncon:
            feet = self._geom_foot[d.contact.geom[:ncon]].tolist()  # the feet (or -1) of each contact's two geoms
            for i, (f0, f1) in enumerate(feet):  # a few contacts: a Python loop beats numpy's overhead
                if f0 < 0 and f1 < 0:
                    continue
                mujoco.mj_contactForce(m, d, i, self._f6)
                normal_N = abs(self._f6[0])
                for side in {f0, f1} - {-1}:  # a foot-to-foot contact loads both
                    totals[side] += normal_N
        return dict(zip(SIDES, totals))

    def hand_wrench_world(self) -> dict[str, np.ndarray]:
        """External wrench on each hand (world frame, about the hand site) from the wrist F/T sensor.

        MuJoCo's force/torque sensor reports, in the sensor site frame, the wrench the hand body
        receives from its parent (the wrist). The hand's own weight is removed (static compensation),
        the sign flipped so that the result is the load the object puts on the hand, and the torque
        moved to the hand site, where the WBC applies the load.
        """
        if not self.measure_hands:
            return {s: np.zeros(6) for s in SIDES}
        d = self.scene.data
        out = {}
        for s, fadr, tadr, ft_site, hand_site, weight_z_N in self._hands:
            R = d.site_xmat[ft_site].reshape(3, 3)
            w = np.empty(6)
            force = w[:3]
            np.matmul(R, d.sensordata[fadr:fadr + 3], out=force)
            np.negative(force, out=force)
            force[2] -= weight_z_N  # remove the hand's own weight
            w[3:] = cross3(d.site_xpos[ft_site] - d.site_xpos[hand_site], force) - R @ d.sensordata[tadr:tadr + 3]
            out[s] = w
        return out

    def wrist_ft(self) -> WristFT:
        """The simulated wrist F/T readings as a `WristFT` observation."""
        hands = self.hand_wrench_world()
        return WristFT(hands["left"], hands["right"])

    def read(self, t_s: float) -> SensorReadings:
        """The true IMU and encoder values at time t_s (the IMU's orientation is the pelvis's; its gyro
        and accelerometer those of the last physics step); `sim.sensor_noise` corrupts them."""
        d = self.scene.data
        g, a = self.imu_gyro_adr, self.imu_acc_adr
        imu = ImuReading(quat_world_imu_wxyz=d.qpos[3:7].copy(), gyro_imu_radps=d.sensordata[g:g + 3].copy(),
                         accel_imu_mps2=d.sensordata[a:a + 3].copy())
        return SensorReadings(t_s=float(t_s), imu=imu, joint_pos_rad=d.qpos[JOINT_QPOS].copy(),
                              joint_vel_radps=d.qvel[JOINT_QVEL].copy(),
                              joint_torque_applied_Nm=d.actuator_force[:NUM_JOINTS].copy())

    def proprioception(self, t_s: float) -> Proprioception:
        """The `Proprioception` observation at time t_s."""
        d = self.scene.data
        R = quat_wxyz_to_matrix(d.qpos[3:7])
        return Proprioception(
            t_s=t_s, joint_pos_rad=d.qpos[JOINT_QPOS].copy(), joint_vel_radps=d.qvel[JOINT_QVEL].copy(),
            quat_world_root_wxyz=d.qpos[3:7].copy(), gyro_root_radps=d.sensordata[self.imu_gyro_adr:self.imu_gyro_adr + 3].copy(),
            gravity_root=-R[2], joint_target_rad=self.wbc.joint_targets_rad(),  # R^T (0, 0, -1)
            joint_torque_Nm=self.wbc.last_tau_Nm.copy(), joint_torque_applied_Nm=d.actuator_force[:NUM_JOINTS].copy(),
            base_pos_world_m=d.qpos[0:3].copy(), base_lin_vel_world_mps=d.qvel[0:3].copy(),
        )

