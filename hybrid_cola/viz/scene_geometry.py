"""What a meshcat view draws of a MuJoCo scene: which geoms, their three.js geometry and colour,
and the poses (`NodePose`) of geoms and force arrows at one instant. No server, no I/O."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

with warnings.catch_warnings():  # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as mg
    import meshcat.transformations as mtf

ROOT = "hybrid_cola"  # meshcat path under which the whole scene lives
MUJOCO_DEFAULT_RGBA = (0.5, 0.5, 0.5, 1.0)  # what MuJoCo gives a geom without a colour
_MIN_SCALE = 1e-6  # scale of a hidden arrow (three.js cannot invert a zero scale)

ArrowSpec = tuple[Sequence[float], Sequence[float]]  # (origin_world_m (3,), force_world_N (3,))


@dataclass(frozen=True)
class ViewerConfig:
    """What is drawn and how.

    Attributes:
        groups: geom groups that are drawn.
        skip_collision_duplicates: skip collision geoms (contype or conaffinity != 0) of a body
            that also has a drawn visual-only geom (contype = conaffinity = 0), e.g. the G1's foot
            contact spheres under its foot mesh.
        default_mesh_rgba: colour of mesh geoms that carry MuJoCo's default grey.
        infinite_plane_half_size_m: half side of the box drawn for a plane of size 0 (infinite).
        plane_thickness_m: thickness of the box drawn for a plane; its top is the plane.
        arrow_scale_m_per_N: default arrow length per newton.
        arrow_shaft_radius_m, arrow_head_radius_m, arrow_head_length_m: arrow shape (the head
            shrinks uniformly when the arrow is shorter than two head lengths).
        arrow_rgba: arrow colour.
        camera_target_world_m: point the camera orbits around (world frame, m).
        camera_position_world_m: camera position (world frame, m).
        show_grid: show meshcat's grid at z = 0.
        server_timeout_s: give up on a meshcat server that does not answer within this time.
        capsule_segments: vertices around a capsule (its caps get a quarter as many rings).
    """

    groups: tuple[int, ...] = (0, 1, 2)
    skip_collision_duplicates: bool = True
    default_mesh_rgba: tuple[float, float, float, float] = (0.85, 0.55, 0.25, 1.0)
    infinite_plane_half_size_m: float = 10.0
    plane_thickness_m: float = 0.01
    arrow_scale_m_per_N: float = 0.01
    arrow_shaft_radius_m: float = 0.01
    arrow_head_radius_m: float = 0.025
    arrow_head_length_m: float = 0.06
    arrow_rgba: tuple[float, float, float, float] = (0.9, 0.1, 0.1, 1.0)
    camera_target_world_m: tuple[float, float, float] = (0.0, 0.0, 0.6)
    camera_position_world_m: tuple[float, float, float] = (1.4, 0.8, 0.9)
    show_grid: bool = False
    server_timeout_s: float = 30.0
    capsule_segments: int = 16

    def __post_init__(self) -> None:
        positive = ("infinite_plane_half_size_m", "plane_thickness_m", "arrow_scale_m_per_N",
                    "arrow_shaft_radius_m", "arrow_head_radius_m", "arrow_head_length_m", "server_timeout_s")
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"ViewerConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.capsule_segments < 4:
            raise ValueError(f"ViewerConfig.capsule_segments must be >= 4, got {self.capsule_segments}")
        for name in ("default_mesh_rgba", "arrow_rgba"):
            rgba = getattr(self, name)
            if len(rgba) != 4 or not all(0.0 <= c <= 1.0 for c in rgba):
                raise ValueError(f"ViewerConfig.{name} must be 4 numbers in [0, 1], got {rgba}")
        if np.linalg.norm(np.subtract(self.camera_position_world_m, self.camera_target_world_m)) < 1e-6:
            raise ValueError("ViewerConfig.camera_position_world_m must differ from camera_target_world_m")


class NodePose(NamedTuple):
    """Pose of one meshcat node relative to its parent node.

    Attributes:
        path: meshcat path, e.g. "hybrid_cola/geoms/12_left_knee_link".
        T_parent_node: (4, 4) homogeneous transform, metres.
        scale: (3,) scale along the node's own axes, applied before `T_parent_node`.
    """

    path: str
    T_parent_node: np.ndarray
    scale: np.ndarray

    def matrix(self) -> np.ndarray:
        """(4, 4) transform including the scale: T_parent_node @ diag(scale, 1)."""
        return self.T_parent_node @ np.diag(np.append(self.scale, 1.0))


# ---------------------------------------------------------------------------------------------
# Pure geometry helpers
# ---------------------------------------------------------------------------------------------


def rgba_to_hex(rgba: Sequence[float]) -> int:
    """0xRRGGBB of an rgba colour with components in [0, 1] (alpha ignored)."""
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgba[:3])
    return (r << 16) | (g << 8) | b


def homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(4, 4) transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def rotation_z_to(direction: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) that maps the z axis onto the unit vector of `direction` (3,, nonzero).

    The rotation is the shortest one (about z x direction); for direction = -z it is a half turn
    about x.
    """
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(np.dot(z, d))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def capsule_mesh(radius_m: float, half_length_m: float, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a capsule along z, centred at the origin (MuJoCo's capsule).

    Args:
        radius_m: radius of the cylinder and the two hemispherical caps.
        half_length_m: half length of the cylindrical part (cap centres at z = +-half_length_m).
        segments: vertices around each ring; each cap has max(2, segments // 4) rings.

    Returns:
        (vertices (N, 3) m, faces (M, 3) vertex indices, counter-clockwise seen from outside).
    """
    n_cap = max(2, segments // 4)
    around = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    rings = []  # (ring radius, ring z), bottom to top, poles excluded
    for k in range(1, n_cap + 1):  # bottom cap, up to its equator
        lat = -np.pi / 2 + k * (np.pi / 2) / n_cap
        rings.append((radius_m * np.cos(lat), -half_length_m + radius_m * np.sin(lat)))
    for k in range(n_cap):  # top cap, from its equator
        lat = k * (np.pi / 2) / n_cap
        rings.append((radius_m * np.cos(lat), half_length_m + radius_m * np.sin(lat)))
    verts = [[0.0, 0.0, -half_length_m - radius_m]]
    for rr, z in rings:
        verts.extend([rr * np.cos(a), rr * np.sin(a), z] for a in around)
    verts.append([0.0, 0.0, half_length_m + radius_m])
    top = len(verts) - 1

    def ring(i: int, j: int) -> int:
        return 1 + i * segments + (j % segments)

    faces = [[0, ring(0, j + 1), ring(0, j)] for j in range(segments)]
    for i in range(len(rings) - 1):
        for j in range(segments):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)
            faces.extend([[a, b, c], [a, c, d]])
    last = len(rings) - 1
    faces.extend([ring(last, j), ring(last, j + 1), top] for j in range(segments))
    return np.asarray(verts, dtype=float), np.asarray(faces, dtype=np.int64)


class _WithIntrinsic(mg.Geometry):
    """A meshcat geometry drawn with a fixed extra transform (e.g. three.js y-axis -> z-axis).

    meshcat 0.3.2's `Object.lower` writes `intrinsic_transform().flatten()` (row-major) where
    three.js reads a column-major matrix, so `intrinsic_transform` returns the transpose of
    T_node_geometry (its own Ellipsoid only works because a diagonal matrix is symmetric).
    """

    def __init__(self, inner: mg.Geometry, T_node_geometry: np.ndarray):
        super().__init__()
        self.inner = inner
        self.uuid = inner.uuid
        self.T_node_geometry = T_node_geometry @ inner.intrinsic_transform()

    def lower(self, object_data):
        return self.inner.lower(object_data)

    def intrinsic_transform(self) -> np.ndarray:
        return self.T_node_geometry.T


_Y_TO_Z = mtf.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0])  # three.js cylinders are along y


def z_cylinder(height_m: float, radius_top_m: float, radius_bottom_m: float, z_offset_m: float = 0.0) -> mg.Geometry:
    """Meshcat cylinder (or cone) along z, centred at z = z_offset_m; radius_top is at +z."""
    cyl = mg.Cylinder(height_m, radiusTop=radius_top_m, radiusBottom=radius_bottom_m)
    return _WithIntrinsic(cyl, mtf.translation_matrix([0.0, 0.0, z_offset_m]) @ _Y_TO_Z)


def geom_rgba(model: mujoco.MjModel, geom_id: int, cfg: ViewerConfig) -> np.ndarray:
    """Colour (4,) of a geom: its rgba, else its material's, else `cfg.default_mesh_rgba` for meshes."""
    rgba = np.array(model.geom_rgba[geom_id], dtype=float)
    is_default = np.allclose(rgba, MUJOCO_DEFAULT_RGBA)
    mat = int(model.geom_matid[geom_id])
    if is_default and mat >= 0:
        rgba = np.array(model.mat_rgba[mat], dtype=float)
        is_default = np.allclose(rgba, MUJOCO_DEFAULT_RGBA)
    if is_default and model.geom_type[geom_id] == mujoco.mjtGeom.mjGEOM_MESH:
        rgba = np.array(cfg.default_mesh_rgba, dtype=float)
    return rgba


def geom_geometry(model: mujoco.MjModel, geom_id: int, cfg: ViewerConfig) -> mg.Geometry | None:
    """Meshcat geometry of a geom in the geom's own frame, or None for types not drawn (hfield, sdf)."""
    gtype, size = model.geom_type[geom_id], model.geom_size[geom_id]
    G = mujoco.mjtGeom
    if gtype == G.mjGEOM_MESH:
        mesh = int(model.geom_dataid[geom_id])
        v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
        f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
        return mg.TriangularMeshGeometry(model.mesh_vert[v0:v0 + nv], model.mesh_face[f0:f0 + nf])
    if gtype == G.mjGEOM_BOX:
        return mg.Box(2.0 * size[:3])
    if gtype == G.mjGEOM_SPHERE:
        return mg.Sphere(float(size[0]))
    if gtype == G.mjGEOM_ELLIPSOID:
        return mg.Ellipsoid(size[:3])
    if gtype == G.mjGEOM_CYLINDER:
        return z_cylinder(2.0 * float(size[1]), float(size[0]), float(size[0]))
    if gtype == G.mjGEOM_CAPSULE:
        verts, faces = capsule_mesh(float(size[0]), float(size[1]), cfg.capsule_segments)
        return mg.TriangularMeshGeometry(verts, faces)
    if gtype == G.mjGEOM_PLANE:
        half = [s if s > 0 else cfg.infinite_plane_half_size_m for s in size[:2]]
        box = mg.Box([2.0 * half[0], 2.0 * half[1], cfg.plane_thickness_m])
        return _WithIntrinsic(box, mtf.translation_matrix([0.0, 0.0, -0.5 * cfg.plane_thickness_m]))
    return None


def drawn_geom_ids(model: mujoco.MjModel, cfg: ViewerConfig) -> list[int]:
    """Ids of the geoms that are drawn: in `cfg.groups`, alpha > 0, of a drawable type, and not a
    collision duplicate of a body that has visual-only geoms (when `cfg.skip_collision_duplicates`)."""
    drawable = {int(t) for t in (mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE,
                                 mujoco.mjtGeom.mjGEOM_ELLIPSOID, mujoco.mjtGeom.mjGEOM_CYLINDER,
                                 mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_PLANE)}
    ids = [g for g in range(model.ngeom)
           if int(model.geom_group[g]) in cfg.groups and int(model.geom_type[g]) in drawable
           and geom_rgba(model, g, cfg)[3] > 0.0]
    if not cfg.skip_collision_duplicates:
        return ids
    is_visual = {g: model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0 for g in ids}
    bodies_with_visual = {int(model.geom_bodyid[g]) for g in ids if is_visual[g]}
    return [g for g in ids if is_visual[g] or int(model.geom_bodyid[g]) not in bodies_with_visual]


def geom_path(model: mujoco.MjModel, geom_id: int) -> str:
    """Meshcat path of a geom: "<ROOT>/geoms/<id>_<geom name or body name>"."""
    name = model.geom(geom_id).name or model.body(int(model.geom_bodyid[geom_id])).name
    return f"{ROOT}/geoms/{geom_id}_{name}"


def arrow_poses(name: str, origin_world_m: Sequence[float], force_world_N: Sequence[float],
                scale_m_per_N: float, cfg: ViewerConfig) -> list[NodePose]:
    """Poses of the three nodes of a force arrow (group, shaft, head).

    The group sits at the origin with its z axis along the force; the shaft (unit cylinder from
    z = 0 to 1) is stretched to length L - h and the head (cone of length `cfg.arrow_head_length_m`
    with its base at z = 0) is moved to z = L - h and scaled by h / head_length, where
    L = |force| * scale_m_per_N and h = min(head_length, L / 2). A zero force hides the arrow
    (scale 1e-6).

    Returns:
        [group, shaft, head] NodePoses; the shaft and head are relative to the group.
    """
    force = np.asarray(force_world_N, dtype=float)
    length_m = float(np.linalg.norm(force)) * scale_m_per_N
    base = f"{ROOT}/arrows/{name}"
    if length_m < 1e-9:
        hidden = np.full(3, _MIN_SCALE)
        return [NodePose(base, homogeneous(np.eye(3), np.asarray(origin_world_m, float)), hidden),
                NodePose(f"{base}/shaft", np.eye(4), np.ones(3)),
                NodePose(f"{base}/head", np.eye(4), np.ones(3))]
    head_m = min(cfg.arrow_head_length_m, 0.5 * length_m)
    shaft_m = length_m - head_m
    head_scale = head_m / cfg.arrow_head_length_m
    return [NodePose(base, homogeneous(rotation_z_to(force), np.asarray(origin_world_m, float)), np.ones(3)),
            NodePose(f"{base}/shaft", np.eye(4), np.array([1.0, 1.0, max(shaft_m, _MIN_SCALE)])),
            NodePose(f"{base}/head", mtf.translation_matrix([0.0, 0.0, shaft_m]), np.full(3, head_scale))]


def geom_poses(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: Sequence[int]) -> list[NodePose]:
    """World poses of the given geoms from `data.geom_xpos` / `data.geom_xmat` (after mj_forward)."""
    return [NodePose(geom_path(model, g), homogeneous(data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]), np.ones(3))
            for g in geom_ids]


# ---------------------------------------------------------------------------------------------
# The shared scene drawer
# ---------------------------------------------------------------------------------------------
