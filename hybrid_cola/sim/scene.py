"""The MuJoCo scene: G1 + terrain + carried object + the partner's support body.

Layout (world z up, the robot starts at the origin facing +x, the partner in front of it at +x):

- robot: `robots.models.g1_mjspec()`, the first body, so qpos[0:36], qvel[0:35], ctrl[0:29];
- terrain: a plane (flat), plus for "slope" a ramp (a rotated thin box) rising along +x from
  x = `slope_start_x_m`; both conaffinity 1, so that only the feet's contact spheres touch them;
- partner ("support body", as in the COLA paper): a small body driven from the world by 4
  actuated joints, slide x, slide y, slide z (world axes) and hinge yaw (world z); the partner body's
  origin IS the partner's end of the object. Its slide qpos are the end's world position (the body's
  own `pos` is the origin). Actuators are force/torque motors: ctrl = force (N) / torque (N m)
  applied by the partner on the object end, world frame;
- object: a child of the partner body through two passive, damped, limited hinges (pitch about the
  partner's y, then roll about the object's x), so world -> object is a 6-DoF joint
  (x, y, z, yaw actuated; pitch, roll passive). Object frame: origin at the partner end (the +x end
  face), x along the long axis towards the partner; the solid spans x in [-L, 0];
- grasp: each `*_rubber_hand` body (which holds the wrist F/T site, so the sensors see the load) is
  welded to the object at the hand site (`left_hand` / `right_hand`) of the initial configuration.
  `object_robot_end` is the midpoint of the two grasp points, `grasp_inset_m` in from the -x face.

Collisions: the object and the partner have contype = conaffinity = 0; the robot collides with the
terrain only through its foot spheres. The physics loop therefore stays fast (see the report in the
module tests).

Grasp softness (a modelling choice): the two welds plus the arms form a closed kinematic loop; rigid
welds over-constrain it and fight the arm controller. The welds use a soft `solref` (time constant
`weld_timeconst_s`, default 0.03 s, critically damped) and `weld_torquescale` (default 0.3) < 1,
which lowers the priority of the angular part of each weld against its positional part, so each hand
mostly transmits a force at its grasp point (the object's orientation is then set by the two grasp
points and the partner's end, as when carrying with two hands and a partner).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from hybrid_cola.robots import g1
from hybrid_cola.robots.models import HAND_BODIES, MujocoRobotConfig, check_contact_options, g1_mjspec
from hybrid_cola.sim.objects import ObjectSpec, get_object
from hybrid_cola.types import GRAVITY_MPS2, PHYSICS_DT_S
from hybrid_cola.validation import is_finite_nonnegative, is_finite_positive

__all__ = ["GRAVITY_MPS2"]  # re-exported: tests and callers read the scene's gravity here
TERRAINS = ("flat", "slope")
NUM_ROBOT_QPOS, NUM_ROBOT_QVEL, NUM_ROBOT_CTRL = g1.NQ, g1.NV, g1.NUM_JOINTS
SIDES = g1.SIDES
PARTNER_SLIDES = ("partner_x", "partner_y", "partner_z")
PARTNER_YAW = "partner_yaw"
OBJECT_HINGES = ("object_pitch", "object_roll")
OBJECT_BODY, PARTNER_BODY = "object", "partner"
ROBOT_END_SITE, PARTNER_END_SITE = "object_robot_end", "object_partner_end"
_RAMP_HALF_SIZE_M = (5.0, 5.0, 0.05)  # ramp along the slope, across, thickness/2
_FLOOR_HALF_SIZE_M = 20.0


@dataclass(frozen=True)
class SceneConfig:
    """What to build: object, terrain, physics and grasp parameters, randomised quantities.

    object_name: key of `sim.objects.OBJECTS`, or None for the robot alone (no partner, no object).
    terrain: "flat" or "slope" (flat for x < slope_start_x_m, then an up-slope of slope_deg along +x).
    friction: sliding friction of the ground and of the foot spheres.
    friction_cone, impratio: MuJoCo's friction cone and frictional-to-normal impedance ratio of
        the contacts (`robots.models.MujocoRobotConfig`: the defaults keep a stance foot from creeping).
    object_mass_scale: multiplies the registry mass of the object (domain randomisation).
    base_mass_offset_kg: added to the pelvis mass (domain randomisation).
    partner_mass_kg: mass of the partner's support body.
    grasp_inset_m: distance from the object's -x end face to the grasp line (the hands).
    weld_timeconst_s, weld_dampratio: MuJoCo `solref` of the two hand welds.
    weld_torquescale: weight of the angular residual of the welds (1 = full weld, 0 = ball joint).
    hinge_damping_Nms_per_rad, hinge_limit_deg: the passive pitch/roll hinges of the object.
    partner_slide_force_max_N, partner_yaw_torque_max_Nm: partner actuator ctrl ranges.
    """

    object_name: str | None = "box"
    terrain: str = "flat"
    slope_deg: float = 10.0
    slope_start_x_m: float = 1.0
    timestep_s: float = PHYSICS_DT_S  # 200 Hz (COLA's release: 400 Hz; docs/results.md "Rates"), the partner wrench at 200 Hz too
    friction: float = 1.0
    friction_cone: str = MujocoRobotConfig.friction_cone
    impratio: float = MujocoRobotConfig.impratio
    object_mass_scale: float = 1.0
    base_mass_offset_kg: float = 0.0
    partner_mass_kg: float = 1.0
    grasp_inset_m: float = 0.05
    weld_timeconst_s: float = 0.03
    weld_dampratio: float = 1.0
    weld_torquescale: float = 0.3
    hinge_damping_Nms_per_rad: float = 2.0
    hinge_limit_deg: float = 30.0
    partner_slide_force_max_N: float = 300.0
    partner_yaw_torque_max_Nm: float = 10.0
    keep_visual_meshes: bool = True

    def __post_init__(self) -> None:
        if self.object_name is not None:
            get_object(self.object_name)  # raises ValueError naming the known objects
        if self.terrain not in TERRAINS:
            raise ValueError(f"SceneConfig.terrain must be one of {TERRAINS}, got {self.terrain!r}")
        if not 0.0 <= self.slope_deg < 45.0:
            raise ValueError(f"SceneConfig.slope_deg must be in [0, 45), got {self.slope_deg}")
        check_contact_options("SceneConfig", self.friction_cone, self.impratio)
        positive = ("timestep_s", "friction", "object_mass_scale", "partner_mass_kg", "weld_timeconst_s",
                    "weld_dampratio", "hinge_limit_deg", "partner_slide_force_max_N", "partner_yaw_torque_max_Nm")
        for name in positive:
            value = getattr(self, name)
            if not is_finite_positive(value):
                raise ValueError(f"SceneConfig.{name} must be finite and > 0, got {value}")
        for name in ("grasp_inset_m", "hinge_damping_Nms_per_rad", "slope_start_x_m"):
            value = getattr(self, name)
            if not is_finite_nonnegative(value):
                raise ValueError(f"SceneConfig.{name} must be finite and >= 0, got {value}")
        if not 0.0 <= self.weld_torquescale <= 1.0:
            raise ValueError(f"SceneConfig.weld_torquescale must be in [0, 1], got {self.weld_torquescale}")
        if not np.isfinite(self.base_mass_offset_kg):
            raise ValueError(f"SceneConfig.base_mass_offset_kg must be finite, got {self.base_mass_offset_kg}")
        if self.weld_timeconst_s < 2.0 * self.timestep_s:
            raise ValueError(f"SceneConfig.weld_timeconst_s must be >= 2 timestep_s, got {self.weld_timeconst_s}")
        if self.object_name is not None and self.grasp_inset_m >= 0.5 * get_object(self.object_name).length_m:
            raise ValueError(f"SceneConfig.grasp_inset_m must be < half the object length, got {self.grasp_inset_m}")


@dataclass(frozen=True)
class PartnerIds:
    """Indices of the partner's support body. Order of the 4-tuples: x, y, z, yaw."""

    body_id: int
    actuator_ids: np.ndarray  # (4,) int, into data.ctrl / data.actuator_force
    qpos_adr: np.ndarray  # (4,) int
    qvel_adr: np.ndarray  # (4,) int


@dataclass(frozen=True)
class ObjectIds:
    """Indices of the carried object. Pairs are (left, right) or (pitch, roll)."""

    body_id: int
    robot_end_site_id: int
    partner_end_site_id: int
    grasp_site_ids: tuple[int, int]
    weld_eq_ids: tuple[int, int]
    hinge_qpos_adr: np.ndarray  # (2,) int: pitch, roll
    hinge_qvel_adr: np.ndarray  # (2,) int


@dataclass(frozen=True)
class Scene:
    """A compiled scene and the indices the episode loop needs.

    `model` is mutable on purpose: `reset` rewrites the weld `eq_data` and the grasp sites'
    `site_pos` for the initial configuration it is given.
    supported_mass_kg: the mass whose weight the partner's gravity feed-forward should carry: its own
        body plus its lever share of the object (object mass * (L/2 - inset) / (L - inset), which is
        mass/2 for a grasp at the end face); 0 without an object.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    config: SceneConfig
    object_spec: ObjectSpec | None
    supported_mass_kg: float
    q_init_joints_rad: np.ndarray  # (29,)
    hand_site_ids: tuple[int, int]  # left, right
    foot_site_ids: tuple[int, int]
    hand_body_ids: tuple[int, int]
    wrist_force_adr: tuple[int, int]  # sensordata address of the (3,) force, left, right
    wrist_torque_adr: tuple[int, int]
    partner: PartnerIds | None = None
    object: ObjectIds | None = None
    robot_qpos: slice = field(default_factory=lambda: slice(0, NUM_ROBOT_QPOS))
    robot_qvel: slice = field(default_factory=lambda: slice(0, NUM_ROBOT_QVEL))
    robot_ctrl: slice = field(default_factory=lambda: slice(0, NUM_ROBOT_CTRL))

    def require_object(self) -> tuple[PartnerIds, ObjectIds, ObjectSpec]:
        """(partner ids, object ids, object spec); raises ValueError for a robot-only scene."""
        if self.partner is None or self.object is None or self.object_spec is None:
            raise ValueError("this scene has no object/partner (SceneConfig.object_name is None)")
        return self.partner, self.object, self.object_spec


def terrain_height_m(cfg: SceneConfig, x_world_m: float) -> float:
    """Ground height (m) at world x (the terrain does not vary with y)."""
    if cfg.terrain == "flat":
        return 0.0
    return float(max(0.0, x_world_m - cfg.slope_start_x_m) * np.tan(np.deg2rad(cfg.slope_deg)))


def supported_mass_kg(cfg: SceneConfig) -> float:
    """Partner body mass + its lever share of the object mass (kg); see `Scene`."""
    if cfg.object_name is None:
        return 0.0
    spec = get_object(cfg.object_name)
    length_m, inset_m = spec.length_m, cfg.grasp_inset_m
    share = (0.5 * length_m - inset_m) / (length_m - inset_m)
    return float(cfg.partner_mass_kg + share * spec.mass_kg * cfg.object_mass_scale)


def _add_terrain(spec: mujoco.MjSpec, cfg: SceneConfig) -> None:
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                           rgb1=[0.32, 0.36, 0.4], rgb2=[0.22, 0.25, 0.28])
    spec.add_material(name="ground", texrepeat=[10, 10], textures=["", tex.name] + [""] * 8)
    friction = [cfg.friction, 0.02, 0.002]
    world = spec.worldbody
    world.add_light(name="sun", pos=[0, 0, 5], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, material="ground",
                   size=[_FLOOR_HALF_SIZE_M, _FLOOR_HALF_SIZE_M, 0.05], contype=1, conaffinity=1, friction=friction)
    if cfg.terrain == "slope":
        angle_rad = np.deg2rad(cfg.slope_deg)
        hx, _, hz = _RAMP_HALF_SIZE_M
        along = np.array([np.cos(angle_rad), 0.0, np.sin(angle_rad)])
        normal = np.array([-np.sin(angle_rad), 0.0, np.cos(angle_rad)])
        centre = np.array([cfg.slope_start_x_m, 0.0, 0.0]) + hx * along - hz * normal  # top edge at the start
        quat = np.array([np.cos(-angle_rad / 2), 0.0, np.sin(-angle_rad / 2), 0.0])  # -angle about y: +x rises
        world.add_geom(name="ramp", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(_RAMP_HALF_SIZE_M),
                       pos=centre.tolist(), quat=quat.tolist(), contype=1, conaffinity=1, friction=friction,
                       rgba=[0.45, 0.42, 0.38, 1.0])


def _add_partner_and_object(spec: mujoco.MjSpec, cfg: SceneConfig, obj: ObjectSpec) -> None:
    partner = spec.worldbody.add_body(name=PARTNER_BODY, pos=[0.0, 0.0, 0.0])
    for name, axis in zip(PARTNER_SLIDES, np.eye(3)):
        partner.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis.tolist(), armature=0.01)
    partner.add_joint(name=PARTNER_YAW, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], armature=0.001)
    partner.add_geom(name="partner_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.06, 0, 0],
                     mass=cfg.partner_mass_kg, contype=0, conaffinity=0, rgba=[0.9, 0.7, 0.55, 0.6])
    for joint, limit in zip(PARTNER_SLIDES + (PARTNER_YAW,),
                            (cfg.partner_slide_force_max_N,) * 3 + (cfg.partner_yaw_torque_max_Nm,)):
        act = spec.add_actuator(name=f"{joint}_motor", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gainprm[0] = 1.0
        act.gear[0] = 1.0
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-limit, limit]

    body = partner.add_body(name=OBJECT_BODY, pos=[0.0, 0.0, 0.0])
    limit_rad = np.deg2rad(cfg.hinge_limit_deg)
    for name, axis in zip(OBJECT_HINGES, ([0, 1, 0], [1, 0, 0])):
        body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis, limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                       range=[-limit_rad, limit_rad], damping=[cfg.hinge_damping_Nms_per_rad, 0.0, 0.0],
                       armature=0.001)
    half = obj.half_size_xyz_m
    body.add_geom(name="object_geom", type=mujoco.mjtGeom.mjGEOM_BOX, size=half.tolist(), pos=[-half[0], 0, 0],
                  mass=obj.mass_kg * cfg.object_mass_scale, contype=0, conaffinity=0, rgba=list(obj.rgba))
    if obj.leg_length_m > 0.0:  # visual only: massless, no collisions
        leg_half = [0.02, 0.02, 0.5 * obj.leg_length_m]
        for sx in (-1, 1):
            for sy in (-1, 1):
                pos = [-half[0] + sx * (half[0] - 0.05), sy * (half[1] - 0.05), -half[2] - leg_half[2]]
                body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=leg_half, pos=pos, mass=0.0, contype=0,
                              conaffinity=0, rgba=list(obj.rgba), group=1)
    body.add_site(name=PARTNER_END_SITE, pos=[0, 0, 0], size=[0.02, 0, 0])
    body.add_site(name=ROBOT_END_SITE, pos=[-(obj.length_m - cfg.grasp_inset_m), 0, 0], size=[0.02, 0, 0])
    for side, sign in zip(SIDES, (1.0, -1.0)):
        # Placeholder position, rewritten by `reset`; it must not be the body origin, else MuJoCo
        # marks the site "sameframe" and ignores later changes of `site_pos`.
        body.add_site(name=f"object_grasp_{side}", pos=[-obj.length_m + cfg.grasp_inset_m, sign * half[1], 0.0],
                      size=[0.015, 0, 0], rgba=[1, 0, 0, 1])
        eq = spec.add_equality(name=f"{side}_grasp_weld", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                               name1=HAND_BODIES[side], name2=OBJECT_BODY)
        eq.solref = [cfg.weld_timeconst_s, cfg.weld_dampratio]
        eq.data = [0.0] * 10 + [cfg.weld_torquescale, 0.0]  # anchor, relpose: set by `reset`
    for site in (PARTNER_END_SITE, ROBOT_END_SITE):
        for sensor_type, suffix in ((mujoco.mjtSensor.mjSENS_FRAMEPOS, "pos"), (mujoco.mjtSensor.mjSENS_FRAMELINVEL, "vel")):
            spec.add_sensor(name=f"{site}_{suffix}", type=sensor_type, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site)


def build_scene(cfg: SceneConfig = SceneConfig(), q_init_joints_rad: np.ndarray | None = None) -> Scene:
    """Compile the scene of `cfg` and `reset` it to `q_init_joints_rad`.

    Args:
        cfg: scene configuration.
        q_init_joints_rad: (29,) initial joint angles in `g1` joint order; default the nominal
            carrying posture `load_g1().nominal_joint_pos_rad()`.

    Returns:
        A `Scene` whose data is at the initial configuration (feet on the ground, object in the hands).
    """
    desc = g1.load_g1()
    q_init = desc.nominal_joint_pos_rad() if q_init_joints_rad is None else np.asarray(q_init_joints_rad, float)
    if q_init.shape != (NUM_ROBOT_CTRL,):
        raise ValueError(f"q_init_joints_rad must have shape (29,), got {q_init.shape}")
    robot_cfg = MujocoRobotConfig(timestep_s=cfg.timestep_s, foot_friction=cfg.friction, friction_cone=cfg.friction_cone,
                                  impratio=cfg.impratio,
                                  keep_visual_meshes=cfg.keep_visual_meshes)
    spec = g1_mjspec(desc, robot_cfg)
    spec.modelname = "hybrid_cola_scene"
    pelvis = spec.body(g1.BASE_LINK)
    if pelvis.mass + cfg.base_mass_offset_kg <= 0.0:
        raise ValueError(f"SceneConfig.base_mass_offset_kg {cfg.base_mass_offset_kg} makes the pelvis mass <= 0")
    pelvis.mass = pelvis.mass + cfg.base_mass_offset_kg
    _add_terrain(spec, cfg)
    obj = get_object(cfg.object_name) if cfg.object_name is not None else None
    if obj is not None:
        _add_partner_and_object(spec, cfg, obj)
    model = spec.compile()
    data = mujoco.MjData(model)

    def site(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)

    def sensor_adr(name: str) -> int:
        return int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)])

    partner_ids = object_ids = None
    if obj is not None:
        joints = [model.joint(n) for n in PARTNER_SLIDES + (PARTNER_YAW,)]
        hinges = [model.joint(n) for n in OBJECT_HINGES]
        partner_ids = PartnerIds(
            body_id=model.body(PARTNER_BODY).id,
            actuator_ids=np.array([model.actuator(f"{j.name}_motor").id for j in joints]),
            qpos_adr=np.array([int(j.qposadr[0]) for j in joints]),
            qvel_adr=np.array([int(j.dofadr[0]) for j in joints]),
        )
        object_ids = ObjectIds(
            body_id=model.body(OBJECT_BODY).id,
            robot_end_site_id=site(ROBOT_END_SITE),
            partner_end_site_id=site(PARTNER_END_SITE),
            grasp_site_ids=tuple(site(f"object_grasp_{s}") for s in SIDES),
            weld_eq_ids=tuple(model.equality(f"{s}_grasp_weld").id for s in SIDES),
            hinge_qpos_adr=np.array([int(j.qposadr[0]) for j in hinges]),
            hinge_qvel_adr=np.array([int(j.dofadr[0]) for j in hinges]),
        )
    scene = Scene(
        model=model, data=data, config=cfg, object_spec=obj, supported_mass_kg=supported_mass_kg(cfg),
        q_init_joints_rad=q_init.copy(),
        hand_site_ids=tuple(site(f"{s}_hand") for s in SIDES),
        foot_site_ids=tuple(site(f"{s}_foot") for s in SIDES),
        hand_body_ids=tuple(model.body(HAND_BODIES[s]).id for s in SIDES),
        wrist_force_adr=tuple(sensor_adr(f"{s}_wrist_force") for s in SIDES),
        wrist_torque_adr=tuple(sensor_adr(f"{s}_wrist_torque") for s in SIDES),
        partner=partner_ids, object=object_ids,
    )
    reset(scene)
    return scene


def _relative_pose(pos_a: np.ndarray, quat_a: np.ndarray, pos_b: np.ndarray, quat_b: np.ndarray):
    """Pose of frame b in frame a: (pos (3,), quat wxyz (4,)) from world poses of a and b."""
    rot_a = np.empty(9)
    mujoco.mju_quat2Mat(rot_a, quat_a)
    quat_a_inv, quat_ab = np.empty(4), np.empty(4)
    mujoco.mju_negQuat(quat_a_inv, quat_a)
    mujoco.mju_mulQuat(quat_ab, quat_a_inv, quat_b)
    return rot_a.reshape(3, 3).T @ (pos_b - pos_a), quat_ab


def reset(scene: Scene, q_init_joints_rad: np.ndarray | None = None) -> None:
    """Put the scene in its initial state (in place): zero velocities and controls, the robot at
    the origin (identity base orientation, joints `q_init_joints_rad` (29,), default
    `scene.q_init_joints_rad`), the lower foot sole at z = 0, and the object level (yaw 0) with its
    robot end at the midpoint of the two hand sites.

    Also rewrites the grasp sites and the weld `eq_data` in `scene.model` so that the welds hold the
    object exactly where it is placed (MuJoCo's default weld pose would come from qpos0).
    """
    m, d = scene.model, scene.data
    q_init = scene.q_init_joints_rad if q_init_joints_rad is None else np.asarray(q_init_joints_rad, float)
    mujoco.mj_resetData(m, d)
    d.qpos[0:7] = [0, 0, 0, 1, 0, 0, 0]
    d.qpos[g1.JOINT_QPOS] = q_init
    mujoco.mj_kinematics(m, d)
    d.qpos[2] = -min(d.site_xpos[i][2] for i in scene.foot_site_ids)
    if scene.object is not None:
        partner, ids, obj = scene.require_object()
        mujoco.mj_kinematics(m, d)
        hands_world_m = np.array([d.site_xpos[i] for i in scene.hand_site_ids])
        end_world_m = hands_world_m.mean(axis=0) + np.array([obj.length_m - scene.config.grasp_inset_m, 0.0, 0.0])
        d.qpos[partner.qpos_adr] = [*end_world_m, 0.0]
        for site_id, hand_world_m in zip(ids.grasp_site_ids, hands_world_m):
            m.site_pos[site_id] = hand_world_m - end_world_m  # object frame = world-aligned here
        mujoco.mj_kinematics(m, d)
        for eq_id, body_id, grasp_site_id in zip(ids.weld_eq_ids, scene.hand_body_ids, ids.grasp_site_ids):
            anchor_in_hand_m, quat_hand_object = _relative_pose(d.xpos[body_id], d.xquat[body_id],
                                                                d.site_xpos[grasp_site_id], d.xquat[ids.body_id])
            m.eq_data[eq_id, 0:3] = m.site_pos[grasp_site_id]  # anchor, object (body2) frame
            m.eq_data[eq_id, 3:6] = anchor_in_hand_m  # the same point, hand (body1) frame
            m.eq_data[eq_id, 6:10] = quat_hand_object
    mujoco.mj_forward(m, d)
