"""What the robot measures in the simulation: proprioception, foot contact forces, wrist F/T.

`RobotSensors` reads them from the scene's `mjData` at the current physics step, as the
observations `controllers.base.Proprioception` / `WristFT` and the WBC's foot forces.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hybrid_cola.controllers.base import Proprioception, WristFT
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
        self.imu_gyro_adr = int(m.sensor_adr[m.sensor("imu_gyro").id])
        self.hand_mass_kg = {s: float(m.body_subtreemass[b]) for s, b in zip(SIDES, scene.hand_body_ids)}
        self.ft_site_ids = tuple(m.site(f"{s}_ft").id for s in SIDES)
        self._f6 = np.zeros(6)

    def foot_forces_N(self) -> dict[str, float]:
        """Normal contact force on each foot (N), side -> float."""
        m, d = self.scene.model, self.scene.data
        out = {s: 0.0 for s in SIDES}
        if d.ncon == 0:
            return out
        pairs = m.geom_bodyid[d.contact.geom[:d.ncon]].tolist()  # the two bodies of each contact
        for s, bid in self.foot_bodies.items():
            for i, (b0, b1) in enumerate(pairs):  # a few contacts: a Python loop beats numpy's overhead
                if b0 == bid or b1 == bid:
                    mujoco.mj_contactForce(m, d, i, self._f6)
                    out[s] += abs(self._f6[0])
        return out

    def hand_wrench_world(self) -> dict[str, np.ndarray]:
        """External wrench on each hand (world frame, about the hand site) from the wrist F/T sensor.

        MuJoCo's force/torque sensor reports, in the sensor site frame, the wrench the hand body
        receives from its parent (the wrist). The hand's own weight is removed (static compensation),
        the sign flipped so that the result is the load the object puts on the hand, and the torque
        moved to the hand site, where the WBC applies the load.
        """
        d, scene = self.scene.data, self.scene
        gravity_z_mps2 = scene.model.opt.gravity[2]
        out = {}
        for s, fadr, tadr, ft_site, hand_site in zip(SIDES, scene.wrist_force_adr, scene.wrist_torque_adr,
                                                     self.ft_site_ids, scene.hand_site_ids):
            if not self.measure_hands:
                out[s] = np.zeros(6)
                continue
            R = d.site_xmat[ft_site].reshape(3, 3)
            force = -(R @ d.sensordata[fadr:fadr + 3])
            force[2] -= self.hand_mass_kg[s] * gravity_z_mps2  # remove the hand's own weight
            torque = -(R @ d.sensordata[tadr:tadr + 3]) + cross3(d.site_xpos[ft_site] - d.site_xpos[hand_site], force)
            out[s] = np.concatenate([force, torque])
        return out

    def wrist_ft(self) -> WristFT:
        """The simulated wrist F/T readings as a `WristFT` observation."""
        hands = self.hand_wrench_world()
        return WristFT(hands["left"], hands["right"])

    def proprioception(self, t_s: float) -> Proprioception:
        """The `Proprioception` observation at time t_s."""
        d = self.scene.data
        R = quat_wxyz_to_matrix(d.qpos[3:7])
        return Proprioception(
            t_s=t_s, joint_pos_rad=d.qpos[JOINT_QPOS].copy(), joint_vel_radps=d.qvel[JOINT_QVEL].copy(),
            quat_world_root_wxyz=d.qpos[3:7].copy(), gyro_root_radps=d.sensordata[self.imu_gyro_adr:self.imu_gyro_adr + 3].copy(),
            gravity_root=R.T @ np.array([0.0, 0.0, -1.0]), joint_target_rad=self.wbc.joint_targets_rad(),
            joint_torque_Nm=self.wbc.last_tau_Nm.copy(), joint_torque_applied_Nm=d.actuator_force[:NUM_JOINTS].copy(),
            base_pos_world_m=d.qpos[0:3].copy(), base_lin_vel_world_mps=d.qvel[0:3].copy(),
        )


def hand_wrench_or_zero(hand_wrench_world: dict[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    """The hand wrenches a controller tells the WBC (side -> (6,)), zeros when it tells none."""
    if hand_wrench_world is None:
        return {s: np.zeros(6) for s in SIDES}
    return {s: np.asarray(hand_wrench_world[s], dtype=float) for s in SIDES}
