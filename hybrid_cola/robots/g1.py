"""Unitree G1 29-DoF: the one source of truth for joint order and robot constants.

Everything (MuJoCo model, Pinocchio/PlaCo model, controllers, observations) takes the joint
order, limits and frame offsets from here. The numbers are parsed from example-robot-data's URDF;
only what the URDF does not hold (rotor armature, the extra frames PlaCo needs, the nominal
posture) is written below.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
import site
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

URDF_RELATIVE = "robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"
MESH_PACKAGE_PREFIX = "package://example-robot-data/robots/g1_description/meshes/"
ENV_URDF = "HYBRID_COLA_G1_URDF"

SIDES = ("left", "right")  # the two arms and legs: frames "{side}_hand", "{side}_foot", ...
NUM_JOINTS = 29  # actuated joints, in `G1Description.joint_names` order
BASE_LINK = "pelvis"  # the URDF's root link: the floating base (MuJoCo free joint, the bench's "robot base")
BASE_NQ, BASE_NV = 7, 6  # floating base: position + quaternion; linear + angular velocity
NQ = BASE_NQ + NUM_JOINTS  # 36: the robot's generalised coordinates (MuJoCo qpos, Pinocchio q)
NV = BASE_NV + NUM_JOINTS  # 35: the robot's generalised velocities (MuJoCo qvel, Pinocchio v)
JOINT_QPOS = slice(BASE_NQ, NQ)  # the joint angles within the robot's qpos
JOINT_QVEL = slice(BASE_NV, NV)  # the joint velocities within the robot's qvel
ARM_JOINT_PARTS = ("shoulder", "elbow", "wrist")  # a joint whose name holds one of these moves a hand only


class RobotDescriptionError(RuntimeError):
    """The robot description (URDF, meshes) cannot be found or is malformed."""


# Rotor inertia (kg m^2) per actuator class, as in MuJoCo Menagerie's G1 (reflected through the gears).
_ARMATURE_BY_EFFORT_NM = {88.0: 0.010177520, 139.0: 0.025101925, 35.0: 0.00721945, 25.0: 0.003609725, 5.0: 0.00425}

# Extra fixed frames: name -> (parent link, xyz offset in the parent frame, metres).
# Sole centre: the URDF's 4 contact spheres (r 0.005 at z -0.03, x -0.05..0.12) give a sole plane
# at z -0.035 and a centre at x 0.035.
FOOT_CONTACT_SPHERES_XYZ = (  # in *_ankle_roll_link, from the URDF
    (-0.05, 0.025, -0.03),
    (-0.05, -0.025, -0.03),
    (0.12, 0.03, -0.03),
    (0.12, -0.03, -0.03),
)
FOOT_SPHERE_RADIUS_M = 0.005
SOLE_CORNER_FRAMES = tuple(f"sole_{i}" for i in range(len(FOOT_CONTACT_SPHERES_XYZ)))  # "{side}_sole_{i}"

EXTRA_FRAMES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "trunk": ("torso_link", (0.0, 0.0, 0.0)),
    "left_foot": ("left_ankle_roll_link", (0.035, 0.0, -0.035)),
    "right_foot": ("right_ankle_roll_link", (0.035, 0.0, -0.035)),
    "left_hand": ("left_wrist_yaw_link", (0.10, 0.0, 0.0)),
    "right_hand": ("right_wrist_yaw_link", (0.10, 0.0, 0.0)),
    # the sole's corners: each contact sphere's lowest point (the QP's point contacts)
    **{f"{side}_{corner}": (f"{side}_ankle_roll_link", (x, y, round(z - FOOT_SPHERE_RADIUS_M, 6)))
       for side in SIDES for corner, (x, y, z) in zip(SOLE_CORNER_FRAMES, FOOT_CONTACT_SPHERES_XYZ)},
}

# Frames PlaCo's HumanoidRobot looks up at load time (it warns on stderr without them); not used otherwise.
PLACO_BOOKKEEPING_FRAMES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "left_hip_yaw": ("left_hip_yaw_link", (0.0, 0.0, 0.0)),
    "head_base": ("head_link", (0.0, 0.0, 0.0)),
    "head_pitch": ("head_link", (0.0, 0.0, 0.0)),
    "camera": ("head_link", (0.0, 0.0, 0.0)),
}


# Nominal carrying posture (rad): bent knees (PlaCo needs them bent before reach_initial_pose),
# forearms forward so that both hands hold an object in front of the pelvis.
NOMINAL_JOINT_POS_RAD: dict[str, float] = {
    "left_hip_pitch_joint": -0.35, "right_hip_pitch_joint": -0.35,
    "left_knee_joint": 0.7, "right_knee_joint": 0.7,
    "left_ankle_pitch_joint": -0.35, "right_ankle_pitch_joint": -0.35,
    "left_shoulder_pitch_joint": 0.2, "right_shoulder_pitch_joint": 0.2,
    "left_shoulder_roll_joint": 0.25, "right_shoulder_roll_joint": -0.25,
    "left_elbow_joint": 0.9, "right_elbow_joint": 0.9,
}


@dataclass(frozen=True)
class JointSpec:
    """One actuated revolute joint of the URDF."""

    name: str
    lower_rad: float
    upper_rad: float
    effort_Nm: float
    velocity_radps: float
    armature_kgm2: float


@dataclass(frozen=True)
class G1Description:
    """Parsed G1 constants. `joints` is THE joint order (URDF order = MuJoCo = Pinocchio)."""

    urdf_path: Path
    mesh_dir: Path
    joints: tuple[JointSpec, ...]
    total_mass_kg: float

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    @property
    def effort_limits_Nm(self) -> np.ndarray:
        return np.array([j.effort_Nm for j in self.joints])

    @property
    def lower_limits_rad(self) -> np.ndarray:
        return np.array([j.lower_rad for j in self.joints])

    @property
    def upper_limits_rad(self) -> np.ndarray:
        return np.array([j.upper_rad for j in self.joints])

    @property
    def armature_kgm2(self) -> np.ndarray:
        return np.array([j.armature_kgm2 for j in self.joints])

    @property
    def arm_joint_mask(self) -> np.ndarray:
        """(29,) bool: the arm joints (shoulder, elbow, wrist of both sides), in joint order."""
        return np.array([any(part in n for part in ARM_JOINT_PARTS) for n in self.joint_names])

    def nominal_joint_pos_rad(self) -> np.ndarray:
        """Nominal carrying posture, shape (29,), in joint order."""
        return np.array([NOMINAL_JOINT_POS_RAD.get(n, 0.0) for n in self.joint_names])

    def joint_index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"unknown G1 joint {name!r}") from None


def _candidate_prefixes() -> list[Path]:
    dirs = []
    for p in list(site.getsitepackages()) + [site.getusersitepackages()] + sys.path:
        if p:
            dirs.append(Path(p) / "cmeel.prefix" / "share" / "example-robot-data")
    dirs.append(Path(sys.prefix) / "share" / "example-robot-data")
    dirs.append(Path("/opt/openrobots/share/example-robot-data"))
    return dirs


def find_g1_urdf() -> Path:
    """Locate the G1 29-DoF URDF (env var HYBRID_COLA_G1_URDF overrides).

    Raises:
        RobotDescriptionError: naming the paths searched when it is missing.
    """
    override = os.environ.get(ENV_URDF)
    if override:
        path = Path(override)
        if not path.is_file():
            raise RobotDescriptionError(f"robot description not found: {ENV_URDF}={override} is not a file")
        return path
    tried = []
    for prefix in _candidate_prefixes():
        path = prefix / URDF_RELATIVE
        tried.append(str(path))
        if path.is_file():
            return path
    raise RobotDescriptionError(
        "robot description not found: G1 URDF missing (install example-robot-data==6.0.0 "
        f"or set {ENV_URDF}); searched {tried[0]} and {len(tried) - 1} other places"
    )


_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
# Numeric attributes of a URDF, all checked when it is loaded: the element (a path under <link> or
# <joint>, "*" = any child) -> {attribute: how many numbers}. URDF defaults the optional ones.
_URDF_NUMBERS: dict[str, dict[str, dict[str, int]]] = {
    "link": {
        "*/origin": {"xyz": 3, "rpy": 3},  # inertial, visual and collision frames
        "inertial/mass": {"value": 1},
        "inertial/inertia": {k: 1 for k in _INERTIA},
        "*/geometry/box": {"size": 3},
        "*/geometry/sphere": {"radius": 1},
        "*/geometry/cylinder": {"radius": 1, "length": 1},
        "*/geometry/mesh": {"scale": 3},
    },
    "joint": {
        "origin": {"xyz": 3, "rpy": 3},
        "axis": {"xyz": 3},
        "limit": {"lower": 1, "upper": 1, "effort": 1, "velocity": 1},
        "dynamics": {"damping": 1, "friction": 1},
        "safety_controller": {"soft_lower_limit": 1, "soft_upper_limit": 1, "k_position": 1, "k_velocity": 1},
        "calibration": {"rising": 1, "falling": 1},
        "mimic": {"multiplier": 1, "offset": 1},
    },
}
# (owner tag, element path, attribute) that URDF requires whenever the element is present
_URDF_REQUIRED: set[tuple[str, str, str]] = {
    ("link", "inertial/mass", "value"),
    *(("link", "inertial/inertia", k) for k in _INERTIA),
    ("link", "*/geometry/box", "size"),
    ("link", "*/geometry/sphere", "radius"),
    ("link", "*/geometry/cylinder", "radius"),
    ("link", "*/geometry/cylinder", "length"),
}


def _owner_label(owner: ET.Element) -> str:
    """"joint 'left_knee_joint'" / "link 'pelvis'" (or "a <joint> without a name")."""
    name = owner.get("name")
    return f"{owner.tag} {name!r}" if name else f"a <{owner.tag}> without a name"


def urdf_error(path: Path, owner: ET.Element, element: ET.Element, attributes: tuple[str, ...], problem: str
               ) -> RobotDescriptionError:
    """RobotDescriptionError "robot description <path>: joint 'x': <limit effort='abc'>: not a number".

    Args:
        path: the URDF file the user gave (or found), never a generated copy.
        owner: the <link> / <joint> element; element: its child at fault; attributes: the ones quoted.
        problem: what is wrong, e.g. "not a number".
    """
    quoted = "".join(f" {a}={element.get(a)!r}" for a in attributes if element.get(a) is not None)
    return RobotDescriptionError(f"robot description {path}: {_owner_label(owner)}: <{element.tag}{quoted}>: {problem}")


def urdf_numbers(path: Path, owner: ET.Element, element: ET.Element, attribute: str, count: int = 1,
                 required: bool = False) -> tuple[float, ...] | None:
    """The `count` finite numbers of `element`'s `attribute` (None when absent and not required).

    Raises:
        RobotDescriptionError: naming the file, the link / joint, the element and the attribute,
            e.g. "... joint 'left_hip_pitch_joint': <limit effort='abc'>: not a number".
    """
    text = element.get(attribute)
    if text is None:
        if required:
            raise urdf_error(path, owner, element, (), f"{attribute} missing")
        return None
    what = "a number" if count == 1 else f"{count} numbers"
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise urdf_error(path, owner, element, (attribute,), f"not {what}") from None
    if len(values) != count:
        raise urdf_error(path, owner, element, (attribute,), f"not {what}")
    if not all(math.isfinite(v) for v in values):
        raise urdf_error(path, owner, element, (attribute,), f"not {'a finite number' if count == 1 else 'finite'}")
    return values


def check_urdf_numbers(path: Path, root: ET.Element) -> None:
    """Check every numeric attribute of `_URDF_NUMBERS` in a parsed URDF (`urdf_numbers` raises)."""
    for tag, elements in _URDF_NUMBERS.items():
        for owner in root.findall(tag):
            for element_path, attributes in elements.items():
                for element in owner.findall(element_path):
                    for attribute, count in attributes.items():
                        urdf_numbers(path, owner, element, attribute, count,
                                     required=(tag, element_path, attribute) in _URDF_REQUIRED)


def check_urdf_tree(path: Path, root: ET.Element) -> None:
    """Every <joint> has a <parent link> and a <child link> naming a <link> of the file."""
    links = {link.get("name") for link in root.findall("link")}
    for joint in root.findall("joint"):
        for tag in ("parent", "child"):
            element = joint.find(tag)
            if element is None:
                raise RobotDescriptionError(f"robot description {path}: {_owner_label(joint)}: <{tag}> missing")
            if element.get("link") not in links:
                raise urdf_error(path, joint, element, ("link",), "no such link" if element.get("link") else "link missing")


def check_urdf_physics(path: Path, root: ET.Element) -> float:
    """Check that the URDF describes a physical body; returns the total mass (kg).

    Every link with mass > 0 and an <inertia> has a positive definite inertia matrix whose principal
    moments satisfy the triangle inequality (A + B >= C), every moving joint's <axis xyz> has norm
    > 1e-9, and the masses sum to > 0. The numbers are parsed (`check_urdf_numbers`) before.

    Raises:
        RobotDescriptionError: naming the file, the link / joint, the element and the attribute.
    """
    total_kg = 0.0
    for link in root.findall("link"):
        element = link.find("inertial/mass")
        if element is None:
            continue
        (mass_kg,) = urdf_numbers(path, link, element, "value", required=True)
        if mass_kg < 0.0:
            raise urdf_error(path, link, element, ("value",), "must be >= 0")
        total_kg += mass_kg
        inertia = link.find("inertial/inertia")
        if mass_kg == 0.0 or inertia is None:
            continue
        ixx, ixy, ixz, iyy, iyz, izz = (urdf_numbers(path, link, inertia, k, required=True)[0] for k in _INERTIA)
        moments_kgm2 = np.linalg.eigvalsh(np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]))
        if moments_kgm2[0] <= 0.0:
            raise urdf_error(path, link, inertia, _INERTIA, f"not positive definite (principal moments "
                             f"{', '.join(f'{m:.3g}' for m in moments_kgm2)} kg m^2)")
        if moments_kgm2[0] + moments_kgm2[1] < moments_kgm2[2] * (1.0 - 1e-9):
            raise urdf_error(path, link, inertia, _INERTIA, f"principal moments {', '.join(f'{m:.3g}' for m in moments_kgm2)} "
                             "kg m^2 break the triangle inequality A + B >= C")
    for joint in root.findall("joint"):
        axis = joint.find("axis")
        if joint.get("type") == "fixed" or axis is None:
            continue
        xyz = urdf_numbers(path, joint, axis, "xyz", 3)
        if xyz is not None and math.sqrt(sum(v * v for v in xyz)) <= 1e-9:
            raise urdf_error(path, joint, axis, ("xyz",), "zero axis (norm must be > 1e-9)")
    if total_kg <= 0.0:
        raise RobotDescriptionError(f"robot description {path}: total mass {total_kg} kg: the <mass value> of the "
                                    "links must sum to > 0")
    return total_kg


def _joint_spec(path: Path, joint: ET.Element) -> JointSpec:
    """JointSpec of an actuated joint: its <limit> needs lower <= upper, effort > 0, velocity > 0."""
    lim = joint.find("limit")
    if lim is None:
        raise RobotDescriptionError(f"robot description {path}: {_owner_label(joint)}: <limit> missing")
    lower, upper, effort, velocity = (urdf_numbers(path, joint, lim, a, required=True)[0]
                                      for a in ("lower", "upper", "effort", "velocity"))
    if lower > upper:
        raise urdf_error(path, joint, lim, ("lower", "upper"), "lower above upper")
    for attribute, value in (("effort", effort), ("velocity", velocity)):
        if value <= 0.0:
            raise urdf_error(path, joint, lim, (attribute,), "must be > 0")
    return JointSpec(name=joint.get("name"), lower_rad=lower, upper_rad=upper, effort_Nm=effort,
                     velocity_radps=velocity, armature_kgm2=_ARMATURE_BY_EFFORT_NM.get(effort, 0.005))


def load_g1(urdf_path: str | None = None) -> G1Description:
    """Parse the G1 URDF (`urdf_path`, else `find_g1_urdf()`) into a `G1Description`.

    Cached per file path and modification time. Every numeric attribute is checked
    (`check_urdf_numbers`), and the masses, inertias and joint axes are physical
    (`check_urdf_physics`); a problem raises RobotDescriptionError naming this file, the link or
    joint, the element and the attribute.
    """
    path = Path(urdf_path) if urdf_path else find_g1_urdf()
    try:
        stat = path.stat()
    except OSError as exc:
        raise RobotDescriptionError(f"robot description unreadable: {path}: {exc.strerror or exc}") from None
    return _load_g1_cached(str(path), stat.st_mtime_ns, stat.st_size)


@functools.lru_cache(maxsize=4)
def _load_g1_cached(path_str: str, mtime_ns: int, size: int) -> G1Description:
    path = Path(path_str)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise RobotDescriptionError(f"robot description unreadable: {path}: {exc}") from None
    check_urdf_numbers(path, root)
    check_urdf_tree(path, root)
    joints = [_joint_spec(path, j) for j in root.findall("joint") if j.get("type") in ("revolute", "continuous")]
    if len(joints) != 29:
        raise RobotDescriptionError(f"robot description {path}: expected 29 actuated joints, found {len(joints)}")
    mass = check_urdf_physics(path, root)
    mesh_dir = path.parent.parent / "meshes"
    if not mesh_dir.is_dir():
        raise RobotDescriptionError(f"robot description incomplete: mesh folder {mesh_dir} missing")
    return G1Description(urdf_path=path, mesh_dir=mesh_dir, joints=tuple(joints), total_mass_kg=mass)


def generated_urdf_text(desc: G1Description, strip_geometry: bool = False) -> str:
    """URDF text with absolute mesh paths and the extra fixed frames of `EXTRA_FRAMES`.

    PlaCo's `HumanoidRobot` needs `trunk`, `left_foot`, `right_foot`; the hands are WBC targets.
    strip_geometry: drop <visual>/<collision> (the controllers need kinematics and inertia only;
    parsing the STL meshes is most of PlaCo's load time).
    """
    text = desc.urdf_path.read_text()
    if strip_geometry:
        text = re.sub(r"<visual>.*?</visual>|<collision>.*?</collision>", "", text, flags=re.S)
    text = text.replace(MESH_PACKAGE_PREFIX, str(desc.mesh_dir) + "/")
    extra = []
    for name, (parent, xyz) in {**EXTRA_FRAMES, **PLACO_BOOKKEEPING_FRAMES}.items():
        extra.append(
            f'  <link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="0"/>'
            f'<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>\n'
            f'  <joint name="{name}_frame_joint" type="fixed"><parent link="{parent}"/><child link="{name}"/>'
            f'<origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="0 0 0"/></joint>\n'
        )
    return text.replace("</robot>", "".join(extra) + "</robot>")


def write_generated_urdf(desc: G1Description, out_dir: Path | None = None, strip_geometry: bool = False) -> Path:
    """Write `generated_urdf_text` to a cache folder and return its path."""
    out_dir = Path(out_dir or os.environ.get("HYBRID_COLA_CACHE", Path.home() / ".cache" / "hybrid_cola"))
    out_dir.mkdir(parents=True, exist_ok=True)
    text = generated_urdf_text(desc, strip_geometry)
    path = out_dir / f"g1_29dof_placo_{hashlib.sha1(text.encode()).hexdigest()[:10]}.urdf"
    if not path.exists():
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        tmp.replace(path)
    return path
