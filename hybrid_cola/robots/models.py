"""Build the MuJoCo and Pinocchio/PlaCo models of the G1 from the same URDF.

MuJoCo: free base (MuJoCo's URDF import fuses the root into the world), torque motors with the URDF
effort limits, armature, collisions only between the feet's contact spheres and the floor, sites
at the frames of `g1.EXTRA_FRAMES`, wrist force/torque sensors and an IMU.

Pinocchio / PlaCo: the generated URDF (absolute mesh paths + the frames PlaCo needs), free-flyer
root, rotor inertia set so that both mass matrices agree.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from hybrid_cola.robots import g1
from hybrid_cola.robots.g1 import G1Description
from hybrid_cola.types import PHYSICS_DT_S

# Wrist F/T sensors sit in the hand bodies that the object is welded to.
HAND_BODIES = {"left": "left_rubber_hand", "right": "right_rubber_hand"}
FOOT_BODIES = {"left": "left_ankle_roll_link", "right": "right_ankle_roll_link"}
JOINT_DAMPING_NMS_PER_RAD = 0.1  # small viscous friction in every joint (MuJoCo side only)
FRICTION_CONES = ("elliptic", "pyramidal")
_MJ_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


@dataclass(frozen=True)
class MujocoRobotConfig:
    """Physics options of the robot model.

    friction_cone, impratio: MuJoCo's friction cone and the ratio of its frictional to normal
    constraint impedance. MuJoCo's contacts are soft: a friction force below its cone's limit
    still lets the contact creep at a speed proportional to that force. With the pyramidal cone
    and impratio 1 (MuJoCo's defaults) a G1 stance foot creeps at ~1 cm/s under its walking
    loads, which a rubber sole on a floor does not, and which leg odometry reads as pelvis
    velocity; the elliptic cone with impratio 100 holds it to ~3 mm/s (docs/state-estimation.md
    "Foot creep") without changing the friction limit itself.
    """

    timestep_s: float = PHYSICS_DT_S
    joint_damping: float = JOINT_DAMPING_NMS_PER_RAD
    foot_friction: float = 1.0
    keep_visual_meshes: bool = True
    friction_cone: str = "elliptic"
    impratio: float = 100.0

    def __post_init__(self) -> None:
        check_contact_options("MujocoRobotConfig", self.friction_cone, self.impratio)


def check_contact_options(owner: str, friction_cone: str, impratio: float) -> None:
    """ValueError naming `owner`'s field unless friction_cone is one of FRICTION_CONES and impratio
    is finite and >= 1."""
    if friction_cone not in FRICTION_CONES:
        raise ValueError(f"{owner}.friction_cone must be one of {FRICTION_CONES}, got {friction_cone!r}")
    if not (np.isfinite(impratio) and impratio >= 1.0):
        raise ValueError(f"{owner}.impratio must be finite and >= 1, got {impratio!r}")


def g1_mjspec(desc: G1Description | None = None, cfg: MujocoRobotConfig = MujocoRobotConfig()) -> mujoco.MjSpec:
    """MjSpec of the G1 alone (no floor): free joint, motors, sites, sensors.

    Motor `i` drives joint `desc.joints[i]`; ctrl is a joint torque in N m, clamped to the URDF
    effort limit.
    """
    desc = desc or g1.load_g1()
    text = desc.urdf_path.read_text().replace(g1.MESH_PACKAGE_PREFIX, "")
    compiler = (
        f'<mujoco><compiler meshdir="{desc.mesh_dir}" discardvisual="false" fusestatic="false" '
        'balanceinertia="true"/></mujoco>'
    )
    head_end = text.index(">", text.index("<robot")) + 1
    text = text[:head_end] + compiler + text[head_end:]
    try:
        spec = mujoco.MjSpec.from_string(text)
    except ValueError as exc:
        raise g1.RobotDescriptionError(f"robot description {desc.urdf_path}: MuJoCo cannot load it: {exc}") from None
    spec.modelname = "g1_29dof"
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = _MJ_CONES[cfg.friction_cone]
    spec.option.impratio = cfg.impratio

    pelvis = spec.body(g1.BASE_LINK)
    pelvis.add_freejoint(name="floating_base")
    pelvis.pos = [0.0, 0.0, 0.8]

    foot_body_names = set(FOOT_BODIES.values())
    for geom in list(spec.geoms):
        is_collision = geom.contype != 0 or geom.conaffinity != 0
        if not is_collision:
            if not cfg.keep_visual_meshes:
                spec.delete(geom)
            continue
        body_name = geom.parent.name
        if body_name in foot_body_names and geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
            geom.contype, geom.conaffinity = 1, 0  # collides with the floor (conaffinity 1) only
            geom.friction = [cfg.foot_friction, 0.02, 0.002]
            geom.condim = 3
        else:
            spec.delete(geom)

    for j in desc.joints:
        joint = spec.joint(j.name)
        joint.armature = j.armature_kgm2
        joint.damping = [cfg.joint_damping, 0.0, 0.0] if np.ndim(joint.damping) else cfg.joint_damping
        act = spec.add_actuator()
        act.name = j.name.replace("_joint", "_motor")
        act.target = j.name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gainprm[0] = 1.0
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-j.effort_Nm, j.effort_Nm]

    for name, (parent, xyz) in g1.EXTRA_FRAMES.items():
        spec.body(parent).add_site(name=name, pos=list(xyz), size=[0.01, 0.01, 0.01])
    for side, body in HAND_BODIES.items():
        spec.body(body).add_site(name=f"{side}_ft", pos=[0, 0, 0], size=[0.005, 0.005, 0.005])
        s = spec.add_sensor(name=f"{side}_wrist_force", type=mujoco.mjtSensor.mjSENS_FORCE, objname=f"{side}_ft")
        s.objtype = mujoco.mjtObj.mjOBJ_SITE
        s = spec.add_sensor(name=f"{side}_wrist_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objname=f"{side}_ft")
        s.objtype = mujoco.mjtObj.mjOBJ_SITE
    pelvis.add_site(name="imu", pos=[0, 0, 0], size=[0.01, 0.01, 0.01])
    for sensor_type, name in ((mujoco.mjtSensor.mjSENS_GYRO, "imu_gyro"), (mujoco.mjtSensor.mjSENS_ACCELEROMETER, "imu_acc")):
        s = spec.add_sensor(name=name, type=sensor_type, objname="imu")
        s.objtype = mujoco.mjtObj.mjOBJ_SITE
    return spec


@contextlib.contextmanager
def _blame_the_source(desc: G1Description, generated_path: Path, loader: str) -> Iterator[None]:
    """Turn a loader's ValueError / RuntimeError on the generated URDF into a RobotDescriptionError
    that names the user's file (`desc.urdf_path`), which the generated copy is made from."""
    try:
        yield
    except (ValueError, RuntimeError) as exc:
        message = str(exc).replace(str(generated_path), str(desc.urdf_path))
        raise g1.RobotDescriptionError(f"robot description {desc.urdf_path}: {loader} cannot load it: {message}") from None


def pinocchio_model(desc: G1Description | None = None):
    """Pinocchio model (free-flyer root) of the generated URDF, rotor inertia set.

    Returns:
        (model, urdf_path) -- `pin.Model` with nq = 36 (xyz, quat xyzw, 29 joints), nv = 35.
    """
    import pinocchio as pin

    desc = desc or g1.load_g1()
    path = g1.write_generated_urdf(desc)
    with _blame_the_source(desc, path, "Pinocchio"):
        model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    for j in desc.joints:
        jid = model.getJointId(j.name)
        model.armature[model.idx_vs[jid]] = j.armature_kgm2
    return model, path


def placo_robot(desc: G1Description | None = None):
    """PlaCo `HumanoidRobot` on the generated URDF, with rotor inertia and torque limits set."""
    import placo

    desc = desc or g1.load_g1()
    path = g1.write_generated_urdf(desc, strip_geometry=True)
    with _blame_the_source(desc, path, "PlaCo"):
        robot = placo.HumanoidRobot(str(path), placo.Flags.ignore_collisions)
    for j in desc.joints:
        robot.set_rotor_inertia(j.name, j.armature_kgm2)
        robot.set_torque_limit(j.name, j.effort_Nm)
    return robot


def mj_qpos_to_pin(qpos_mj: np.ndarray) -> np.ndarray:
    """MuJoCo free-joint qpos (xyz, quat wxyz, joints) -> Pinocchio q (xyz, quat xyzw, joints)."""
    q = np.array(qpos_mj, dtype=float, copy=True)
    q[3:7] = qpos_mj[[4, 5, 6, 3]]
    return q


def mj_qvel_to_pin(qpos_mj: np.ndarray, qvel_mj: np.ndarray) -> np.ndarray:
    """MuJoCo qvel (world linear, local angular) -> Pinocchio v (local linear, local angular)."""
    v = np.array(qvel_mj, dtype=float, copy=True)
    R = quat_wxyz_to_matrix(qpos_mj[3:7])
    v[0:3] = R.T @ qvel_mj[0:3]
    return v


def quat_wxyz_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion (w, x, y, z)."""
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(quat_wxyz, dtype=float))
    return R.reshape(3, 3)
