"""The state of a built scene (`sim.scene.build_scene`): the carried object's and the partner's,
read from qpos / qvel, and the partner's wrench written into the actuators."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hybrid_cola.robots.g1 import JOINT_QVEL, NUM_JOINTS
from hybrid_cola.sim.partner import PartnerState
from hybrid_cola.sim.scene import Scene, terrain_height_m


@dataclass(frozen=True)
class ObjectState:
    """Carried object state, world frame (privileged: for the partner, teacher, metrics).

    pos_com_world_m, vel_com_world_mps: centre of mass (3,).
    rot_world_object: (3, 3) orientation, columns = object axes in the world.
    angvel_world_radps: (3,) angular velocity, world frame.
    pos/vel_robot_end_world_*: the grasp midpoint `object_robot_end` (3,).
    pos/vel_partner_end_world_*: the partner end `object_partner_end` (3,).
    yaw_rad, pitch_rad, roll_rad: the Z-Y-X angles (partner yaw hinge, object pitch, roll hinges).
    """

    pos_com_world_m: np.ndarray
    vel_com_world_mps: np.ndarray
    rot_world_object: np.ndarray
    angvel_world_radps: np.ndarray
    pos_robot_end_world_m: np.ndarray
    vel_robot_end_world_mps: np.ndarray
    pos_partner_end_world_m: np.ndarray
    vel_partner_end_world_mps: np.ndarray
    yaw_rad: float
    pitch_rad: float
    roll_rad: float


def _object_kinematics(scene: Scene) -> tuple[list[list[float]], list[float], float, float, float]:
    """(rot_world_object rows [3][3], angvel_world_radps [3], yaw, pitch, roll) from the joint state,
    as Python floats (this runs several times per control tick: numpy's per-call cost on 3-vectors
    is most of the work)."""
    partner, ids, _ = scene.require_object()
    d = scene.data
    yaw = float(d.qpos[partner.qpos_adr[3]])
    pitch, roll = d.qpos[ids.hinge_qpos_adr].tolist()
    yaw_rate = float(d.qvel[partner.qvel_adr[3]])
    pitch_rate, roll_rate = d.qvel[ids.hinge_qvel_adr].tolist()
    cy, sy, cp, sp, cr, sr = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    # R = Rz(yaw) Ry(pitch) Rx(roll), written out
    rot = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
           [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
           [-sp, cp * sr, cp * cr]]
    # world angular velocity: yaw about z, pitch about Rz's y axis, roll about (Rz Ry)'s x axis
    angvel = [-sy * pitch_rate + cy * cp * roll_rate, cy * pitch_rate + sy * cp * roll_rate, yaw_rate - sp * roll_rate]
    return rot, angvel, yaw, pitch, roll


def object_state(scene: Scene) -> ObjectState:
    """Object state from the current qpos/qvel (exact after `mj_step`, unlike `xpos`, which lags)."""
    partner, ids, obj = scene.require_object()
    d = scene.data
    end_pos_m = d.qpos[partner.qpos_adr[:3]].tolist()
    end_vel_mps = d.qvel[partner.qvel_adr[:3]].tolist()
    rot, (wx, wy, wz), yaw, pitch, roll = _object_kinematics(scene)

    def point(offset_object_m: list[float]) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity (3,) of a point fixed in the object: p_end + r, v_end + w x r."""
        ox, oy, oz = offset_object_m
        rx, ry, rz = (row[0] * ox + row[1] * oy + row[2] * oz for row in rot)
        return (np.array([end_pos_m[0] + rx, end_pos_m[1] + ry, end_pos_m[2] + rz]),
                np.array([end_vel_mps[0] + (wy * rz - wz * ry), end_vel_mps[1] + (wz * rx - wx * rz),
                          end_vel_mps[2] + (wx * ry - wy * rx)]))

    com_pos, com_vel = point([-0.5 * obj.length_m, 0.0, 0.0])
    robot_pos, robot_vel = point(scene.model.site_pos[ids.robot_end_site_id].tolist())
    return ObjectState(com_pos, com_vel, np.array(rot), np.array([wx, wy, wz]), robot_pos, robot_vel,
                       np.array(end_pos_m), np.array(end_vel_mps), yaw, pitch, roll)


def partner_state(scene: Scene) -> PartnerState:
    """The partner end's state (world frame) and the ground height below it, from qpos/qvel."""
    partner, _, _ = scene.require_object()
    d = scene.data
    q = d.qpos[partner.qpos_adr]  # x, y, z, yaw (a copy: fancy indexing)
    v = d.qvel[partner.qvel_adr]
    return PartnerState(
        pos_end_world_m=q[:3],
        vel_end_world_mps=v[:3],
        yaw_object_rad=float(q[3]),
        yaw_rate_object_radps=float(v[3]),
        ground_height_m=terrain_height_m(scene.config, float(q[0])),
    )


def set_partner_wrench(scene: Scene, force_world_N: np.ndarray, yaw_torque_Nm: float) -> None:
    """Write the partner's force (3,) N (world frame) and yaw torque (N m) into `data.ctrl`.

    MuJoCo clamps them to the actuator ctrl ranges (+-300 N, +-10 N m by default).
    """
    partner, _, _ = scene.require_object()
    fx, fy, fz = (float(f) for f in force_world_N)
    scene.data.ctrl[partner.actuator_ids] = (fx, fy, fz, float(yaw_torque_Nm))


def partner_actuator_force(scene: Scene) -> tuple[np.ndarray, float]:
    """(force (3,) N world frame, yaw torque N m) the partner actuators applied in the last step.

    The human effort metric is the norm of force[:2].
    """
    partner, _, _ = scene.require_object()
    forces = scene.data.actuator_force[partner.actuator_ids]
    return forces[:3].copy(), float(forces[3])


def grasp_error_m(scene: Scene) -> np.ndarray:
    """(2,) distance (m) between each hand site and its grasp point on the object (left, right),
    from the current `site_xpos` (valid after `mj_forward` / `mj_kinematics`)."""
    _, ids, _ = scene.require_object()
    d = scene.data
    diff = d.site_xpos[list(scene.hand_site_ids)] - d.site_xpos[list(ids.grasp_site_ids)]  # (2, 3)
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def hand_jacobians_world(scene: Scene) -> np.ndarray:
    """The hand points' translational Jacobians with respect to the joint velocities, (2, 3, 29), world
    frame, in `SIDES` order: d p_world_hand / d qdot_joints (m/rad), at the configuration of the last
    `mj_kinematics` (the start of the last physics step)."""
    m, d = scene.model, scene.data
    out = np.empty((len(scene.hand_site_ids), 3, NUM_JOINTS))
    jacp = np.zeros((3, m.nv))
    for k, site_id in enumerate(scene.hand_site_ids):
        mujoco.mj_jacSite(m, d, jacp, None, site_id)
        out[k] = jacp[:, JOINT_QVEL]
    return out
