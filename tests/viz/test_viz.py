"""Tests of hybrid_cola.viz.meshcat_viewer: geometry helpers, the scene tree built from a MuJoCo
model, the recorded animation, the live viewer's transforms, and a headless-Chromium rendering of
a recording of the G1 (checked against the camera projection of the robot's mesh vertices)."""

from __future__ import annotations

import base64
import contextlib
import ipaddress
import os
import re
import shutil
import signal
import subprocess
import urllib.parse
from pathlib import Path

import matplotlib.image
import mujoco
import numpy as np
import pytest
import umsgpack

from hybrid_cola.robots.models import g1_mjspec
from hybrid_cola.viz import meshcat_server
from hybrid_cola.viz.meshcat_viewer import MeshcatViewer, Recorder
from hybrid_cola.viz.scene_geometry import (
    ROOT,
    ViewerConfig,
    arrow_poses,
    capsule_mesh,
    drawn_geom_ids,
    geom_path,
    geom_rgba,
    rgba_to_hex,
    rotation_z_to,
)

FLOOR_RGBA = [0.3, 0.5, 0.3, 1.0]
BOX_RGBA = [0.2, 0.3, 0.9, 1.0]
PELVIS_Z_M = 0.8
N_G1_MESH_GEOMS = 35  # visual meshes of the G1 (contype 0, group 1); its 8 foot spheres are skipped
SCREEN_W_PX, SCREEN_H_PX = 800, 600
MESHCAT_FOV_Y_DEG = 75.0  # meshcat's default PerspectiveCamera


@pytest.fixture(scope="module")
def scene():
    """G1 standing (pelvis at 0.8 m) on a floor plane, with a box in front of it."""
    spec = g1_mjspec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1], rgba=FLOOR_RGBA)
    box = spec.worldbody.add_body(name="box", pos=[0.6, 0.0, 0.3])
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.1, 0.2, 0.1], rgba=BOX_RGBA)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[:3] = [0.0, 0.0, PELVIS_Z_M]
    data.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    mujoco.mj_forward(model, data)
    return model, data


def page_commands(html: str) -> list[dict]:
    """The meshcat commands (decoded msgpack dicts) inlined in a static meshcat page."""
    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def animation_tracks(commands: list[dict]) -> dict[tuple[str, str], list[dict]]:
    """{(meshcat path, property): keys} of the page's animation."""
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {(a["path"], t["name"]): t["keys"] for a in anim["animations"] for t in a["clip"]["tracks"]}


def last_transforms(commands: list[dict]) -> dict[str, np.ndarray]:
    """{meshcat path: (4, 4) matrix} of the last set_transform of each path."""
    return {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in commands if c["type"] == "set_transform"}


# ------------------------------------------------------------------------------------------ helpers


def test_capsule_mesh_lies_on_capsule_surface_with_outward_faces():
    radius_m, half_m, seg = 0.05, 0.2, 16
    verts, faces = capsule_mesh(radius_m, half_m, seg)
    # distance of every vertex to the axis segment [-half, half] on z is the radius
    z_clamped = np.clip(verts[:, 2], -half_m, half_m)
    dist = np.linalg.norm(verts - np.c_[np.zeros((len(verts), 2)), z_clamped], axis=1)
    np.testing.assert_allclose(dist, radius_m, atol=1e-12)
    assert verts[:, 2].min() == pytest.approx(-0.25) and verts[:, 2].max() == pytest.approx(0.25)
    # 4 rings per cap -> 8 rings of 16 + 2 poles; 2 fans of 16 + 7 bands of 32 triangles
    assert verts.shape == (8 * 16 + 2, 3)
    assert faces.shape == (2 * 16 + 7 * 32, 3)
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    normal = np.cross(b - a, c - a)
    centroid = (a + b + c) / 3
    axis_point = np.c_[np.zeros((len(faces), 2)), np.clip(centroid[:, 2], -half_m, half_m)]
    assert np.all(np.einsum("ij,ij->i", normal, centroid - axis_point) > 0)


@pytest.mark.parametrize("direction", [[1, 0, 0], [0, 0, -2], [0, 0, 3], [1, 1, 1], [0.2, -0.5, -0.1]])
def test_rotation_z_to_maps_z_onto_direction(direction):
    R = rotation_z_to(np.array(direction, dtype=float))
    np.testing.assert_allclose(R @ [0, 0, 1], np.array(direction) / np.linalg.norm(direction), atol=1e-12)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_arrow_poses_long_short_and_zero():
    cfg = ViewerConfig(arrow_head_length_m=0.06)
    # 100 N down at 0.01 m/N: 1 m arrow, 0.94 m shaft, full-size head at 0.94 m
    group, shaft, head = arrow_poses("f", [0.1, 0.2, 0.3], [0, 0, -100], 0.01, cfg)
    assert (group.path, shaft.path, head.path) == (f"{ROOT}/arrows/f", f"{ROOT}/arrows/f/shaft", f"{ROOT}/arrows/f/head")
    np.testing.assert_allclose(group.T_parent_node[:3, 3], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(group.T_parent_node[:3, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(shaft.scale, [1, 1, 0.94])
    np.testing.assert_allclose(head.T_parent_node[:3, 3], [0, 0, 0.94])
    np.testing.assert_allclose(head.scale, [1, 1, 1])
    # 3 N along x: 0.03 m arrow, head shrinks to half of it (0.015 m = 0.25 of 0.06 m)
    group, shaft, head = arrow_poses("f", [0, 0, 0], [3, 0, 0], 0.01, cfg)
    np.testing.assert_allclose(group.T_parent_node[:3, 2], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(shaft.scale, [1, 1, 0.015])
    np.testing.assert_allclose(head.T_parent_node[:3, 3], [0, 0, 0.015])
    np.testing.assert_allclose(head.scale, [0.25, 0.25, 0.25])
    np.testing.assert_allclose(group.matrix() @ head.matrix() @ [0, 0, 0.06, 1], [0.03, 0, 0, 1], atol=1e-12)
    # zero force: the whole arrow shrinks to nothing
    group, _, _ = arrow_poses("f", [0, 0, 0], [0, 0, 0], 0.01, cfg)
    assert np.all(group.scale < 1e-5)


def test_rgba_to_hex_and_default_colours():
    assert rgba_to_hex([1.0, 0.5, 0.0, 1.0]) == 0xFF8000
    xml = """<mujoco><asset><mesh name="tet" vertex="0 0 0 1 0 0 0 1 0 0 0 1"/></asset><worldbody>
        <geom name="m" type="mesh" mesh="tet"/><geom name="s" size="0.1"/>
        <geom name="c" size="0.1" rgba="0 1 0 1"/><geom name="hidden" size="0.1" rgba="1 0 0 0"/>
        <geom name="g4" size="0.1" group="4"/></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    cfg = ViewerConfig(default_mesh_rgba=(1.0, 0.0, 1.0, 1.0))
    np.testing.assert_allclose(geom_rgba(model, model.geom("m").id, cfg), [1, 0, 1, 1])  # default grey mesh
    np.testing.assert_allclose(geom_rgba(model, model.geom("s").id, cfg), [0.5, 0.5, 0.5, 1])  # primitive keeps grey
    np.testing.assert_allclose(geom_rgba(model, model.geom("c").id, cfg), [0, 1, 0, 1])
    # the transparent geom and the group-4 geom are not drawn
    assert [model.geom(g).name for g in drawn_geom_ids(model, cfg)] == ["m", "s", "c"]


def test_drawn_geoms_of_the_g1_scene(scene):
    model, _ = scene
    ids = drawn_geom_ids(model, ViewerConfig())
    types = [int(model.geom_type[g]) for g in ids]
    assert len(ids) == N_G1_MESH_GEOMS + 2
    assert types.count(mujoco.mjtGeom.mjGEOM_MESH) == N_G1_MESH_GEOMS
    assert types.count(mujoco.mjtGeom.mjGEOM_PLANE) == 1 and types.count(mujoco.mjtGeom.mjGEOM_BOX) == 1
    assert mujoco.mjtGeom.mjGEOM_SPHERE not in types  # foot contact spheres: collision duplicates
    # group 0 only: floor, box and the 8 foot spheres (no visual mesh left in the feet)
    ids0 = drawn_geom_ids(model, ViewerConfig(groups=(0,)))
    assert sorted(int(model.geom_type[g]) for g in ids0) == sorted(
        int(t) for t in [mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_BOX] + [mujoco.mjtGeom.mjGEOM_SPHERE] * 8)


@pytest.mark.parametrize("field, value", [("plane_thickness_m", 0.0), ("arrow_head_length_m", -1.0),
                                          ("arrow_rgba", (1.0, 0.0, 0.0)), ("capsule_segments", 2)])
def test_config_rejects_bad_fields(field, value):
    with pytest.raises(ValueError, match=field):
        ViewerConfig(**{field: value})


# ------------------------------------------------------------------------------------------ recording


def test_recorder_keeps_at_most_fps_frames_with_the_geom_poses(scene, tmp_path):
    model, data0 = scene
    data = mujoco.MjData(model)
    data.qpos[:] = data0.qpos
    pelvis_geom = model.body("pelvis").id
    pelvis_geom = [g for g in drawn_geom_ids(model, ViewerConfig()) if model.geom_bodyid[g] == pelvis_geom][0]
    dt_s, step_x_m = 0.008, 0.01
    with Recorder(model, fps=25) as rec:
        recorded = []
        for k in range(50):  # 0.4 s at 125 Hz -> frames round(25 t) = 0..10
            data.qpos[0] = step_x_m * k
            mujoco.mj_forward(model, data)
            arrows = {"push": ([0.0, 0.0, 1.0], [0.0, 20.0, 0.0])} if k >= 18 else None
            if rec.add_frame(data, k * dt_s, arrows=arrows):
                recorded.append(k)
        path = rec.save_html(tmp_path / "rec.html")
        server = rec._server_proc
    assert server.poll() is not None  # the meshcat server subprocess is gone
    # first step of frame j: round(0.2 k) = j  <=>  k = 5 j - 2
    assert recorded == [0] + [5 * j - 2 for j in range(1, 11)]
    assert rec.frame_indices == list(range(11))

    html = path.read_text()
    tracks = animation_tracks(page_commands(html))
    keys = tracks[(f"/meshcat/{geom_path(model, pelvis_geom)}", ".position")]
    assert [k["time"] for k in keys] == list(range(11))
    x_m = np.array([k["value"][0] for k in keys])
    np.testing.assert_allclose(x_m - x_m[0], step_x_m * np.array(recorded), atol=1e-12)
    # the arrow first appears at step 18 = frame 4: hidden (tiny) before, full size from then on
    scale = tracks[(f"/meshcat/{ROOT}/arrows/push", ".scale")]
    assert [k["time"] for k in scale] == list(range(11))
    assert all(max(k["value"]) < 1e-5 for k in scale[:4])
    assert all(k["value"] == [1.0, 1.0, 1.0] for k in scale[4:])
    (quat_key,) = [k for k in tracks[(f"/meshcat/{ROOT}/arrows/push", ".quaternion")] if k["time"] == 4]
    # z -> +y: a quarter turn about -x; three.js quaternions are (x, y, z, w)
    np.testing.assert_allclose(quat_key["value"], [-np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)


def test_live_viewer_sends_geom_and_arrow_transforms(scene):
    model, data = scene
    box_geom = model.body("box").geomadr[0]
    with MeshcatViewer(model) as viewer:
        assert viewer.url.startswith("http://127.0.0.1:")
        viewer.update(data, arrows={"partner": ([0.5, 0.0, 1.0], [0.0, 0.0, -50.0])})
        viewer.set_force_arrow("extra", [0.0, 0.0, 0.0], [10.0, 0.0, 0.0], scale_m_per_N=0.02)
        commands = page_commands(viewer.vis.static_html())
        server = viewer._server_proc
    assert server.poll() is not None
    T = last_transforms(commands)
    np.testing.assert_allclose(T[f"/meshcat/{geom_path(model, box_geom)}"][:3, 3], [0.6, 0.0, 0.3])
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}/arrows/partner"][:3, 3], [0.5, 0.0, 1.0])
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}/arrows/partner"][:3, 2], [0, 0, -1], atol=1e-12)
    # 50 N * 0.01 m/N = 0.5 m: shaft 0.44 m (scale in the matrix), head at 0.44 m
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}/arrows/partner/shaft"][:3, 2], [0, 0, 0.44])
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}/arrows/partner/head"][:3, 3], [0, 0, 0.44])
    # 10 N * 0.02 m/N = 0.2 m along x
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}/arrows/extra/head"][:3, 3], [0, 0, 0.14])
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}/arrows/extra"][:3, 2], [1, 0, 0], atol=1e-12)
    # the scene is shifted so that the camera target is the page origin
    np.testing.assert_allclose(T[f"/meshcat/{ROOT}"][:3, 3], -np.array(ViewerConfig().camera_target_world_m))
    meshes = [c for c in commands if c["type"] == "set_object" and "/geoms/" in c["path"]]
    assert len(meshes) == N_G1_MESH_GEOMS + 2

    # object matrices as three.js reads them (column-major): the y-axis cone/cylinder of three.js
    # is turned onto z, the floor box is lowered so that its top is the plane z = 0
    def object_matrix(path: str) -> np.ndarray:
        (obj,) = [c["object"]["object"] for c in commands if c["type"] == "set_object" and c["path"] == path]
        return np.array(obj["matrix"]).reshape(4, 4).T

    head_m = ViewerConfig().arrow_head_length_m
    head = object_matrix(f"/meshcat/{ROOT}/arrows/extra/head")
    np.testing.assert_allclose(head @ [0, head_m / 2, 0, 1], [0, 0, head_m, 1], atol=1e-12)  # apex
    np.testing.assert_allclose(head @ [0, -head_m / 2, 0, 1], [0, 0, 0, 1], atol=1e-12)  # base centre
    shaft = object_matrix(f"/meshcat/{ROOT}/arrows/extra/shaft")
    np.testing.assert_allclose(shaft @ [0, 0.5, 0, 1], [0, 0, 1, 1], atol=1e-12)
    floor_geom = int(np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)[0])
    floor = object_matrix(f"/meshcat/{geom_path(model, floor_geom)}")
    np.testing.assert_allclose(floor @ [0, 0, ViewerConfig().plane_thickness_m / 2, 1], [0, 0, 0, 1], atol=1e-12)


def listening_addresses(pid: int) -> set[tuple[str, int]]:
    """(ip, port) of the TCP sockets process `pid` listens on (psutil, else /proc/<pid>/fd + /proc/net)."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        return {(c.laddr.ip, c.laddr.port) for c in psutil.Process(pid).net_connections("tcp")
                if c.status == psutil.CONN_LISTEN}
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[len("socket:["):-1])
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state != "0A" or inode not in inodes:  # 0A: TCP_LISTEN
                continue
            hex_ip, hex_port = local.split(":")
            raw = bytes.fromhex(hex_ip)  # 32-bit words in host (little-endian) order
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            out.add((str(ipaddress.ip_address(raw)), int(hex_port, 16)))
    return out


def test_live_viewer_server_listens_on_loopback_only():
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="box" size=".1 .1 .1"/></worldbody></mujoco>')
    with MeshcatViewer(model) as viewer:
        server = viewer._server_proc
        addresses = listening_addresses(server.pid)
        web_port = urllib.parse.urlsplit(viewer.url).port
        zmq_port = int(viewer.vis.window.zmq_url.rsplit(":", 1)[1])
    assert server.poll() is not None  # closed: the server is gone
    assert {port for _, port in addresses} == {web_port, zmq_port}
    assert {ip for ip, _ in addresses} == {"127.0.0.1"}, addresses  # none on 0.0.0.0 or ::


def test_server_exits_when_its_parent_closes_the_pipe():
    proc, zmq_url, web_url = meshcat_server.start_server(timeout_s=30.0)
    try:
        assert zmq_url.startswith("tcp://127.0.0.1:") and web_url.startswith("http://127.0.0.1:")
        proc.stdin.close()  # what the OS does when the process that started the server dies
        assert proc.wait(timeout=30) == 0
    finally:
        meshcat_server.stop_server(proc)


# ------------------------------------------------------------------------------------------ rendering


def project_to_pixels(points_world_m: np.ndarray, cfg: ViewerConfig) -> np.ndarray:
    """Pixel (column, row) of world points in meshcat's camera (vertical fov 75 deg, z up)."""
    target = np.asarray(cfg.camera_target_world_m)
    cam = np.asarray(cfg.camera_position_world_m)
    forward = (target - cam) / np.linalg.norm(target - cam)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = points_world_m - cam
    depth = rel @ forward
    focal_px = 0.5 * SCREEN_H_PX / np.tan(np.radians(MESHCAT_FOV_Y_DEG / 2))
    col = 0.5 * SCREEN_W_PX + focal_px * (rel @ right) / depth
    row = 0.5 * SCREEN_H_PX - focal_px * (rel @ up) / depth
    return np.c_[col, row]


def robot_mesh_vertices_world(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """World positions (N, 3) of all vertices of the drawn mesh geoms."""
    out = []
    for g in drawn_geom_ids(model, ViewerConfig()):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        m = model.geom_dataid[g]
        v = model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m] + model.mesh_vertnum[m]]
        out.append(v @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    return np.concatenate(out)


def record_page(model, data, path: Path, cfg: ViewerConfig) -> Path:
    with Recorder(model, fps=25, cfg=cfg) as rec:
        for k in range(10):
            rec.add_frame(data, 0.04 * k)
        assert rec.n_frames == 10
        return rec.save_html(path)


def screenshot(page: Path, tmp_path: Path, timeout_s: float = 60.0, attempts: int = 3) -> np.ndarray:
    """Screenshot (H, W, 3) in [0, 1] of a page by headless Chromium (software WebGL).

    Software WebGL on a loaded 2-core machine can stall: each attempt is bounded by `timeout_s`
    (the browser is killed), and a stalled attempt is retried with a fresh profile (twice at most),
    waiting 5 s of wall-clock time (`--timeout`) instead of 5 s of Chromium's virtual time, which
    has stalled in all three attempts of a CI run.
    """
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install chromium): cannot render the recording")
    for attempt in range(attempts):
        try:
            wait_flag = "--virtual-time-budget=5000" if attempt == 0 else "--timeout=5000"
            return _screenshot_once(exe, page, tmp_path / f"attempt{attempt}", timeout_s, wait_flag)
        except subprocess.TimeoutExpired:
            if attempt == attempts - 1:
                raise
    raise AssertionError("unreachable")


def _screenshot_once(exe: str, page: Path, tmp_path: Path, timeout_s: float, wait_flag: str) -> np.ndarray:
    tmp_path.mkdir(parents=True, exist_ok=True)
    png = tmp_path / "shot.png"
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader",
            "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={tmp_path / 'chromium-profile'}", f"--window-size={SCREEN_W_PX},{SCREEN_H_PX}",
            wait_flag, f"--screenshot={png}", page.resolve().as_uri()]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:  # timed out: stop chromium and its helper processes
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0 and png.exists(), err.decode(errors="replace")[-2000:]
    return matplotlib.image.imread(png)[:, :, :3]


def test_recording_is_self_contained_and_renders_the_robot(scene, tmp_path):
    model, data = scene
    page = record_page(model, data, tmp_path / "g1.html", ViewerConfig())
    html = page.read_text()
    assert not re.search(r"<script[^>]+src\s*=", html, re.IGNORECASE)
    assert not re.search(r"<link[^>]+href\s*=", html, re.IGNORECASE)
    assert 1e6 < page.stat().st_size < 20e6  # viewer script ~0.9 MB + the G1 meshes (~7 MB)

    img = screenshot(page, tmp_path)
    assert img.shape == (SCREEN_H_PX, SCREEN_W_PX, 3)
    # sky (blue gradient), floor (green) and box (blue) are saturated; the G1 is grey (0.2 / 0.7)
    grey_px = img.max(axis=2) - img.min(axis=2) < 0.1
    grey_px[:25, SCREEN_W_PX // 2:] = False  # meshcat's black "Open Controls" bar
    rows, cols = np.nonzero(grey_px)
    assert grey_px.mean() > 0.02  # a slender robot over half the image height
    # the grey pixels match the camera projection of the robot's mesh vertices
    expected = project_to_pixels(robot_mesh_vertices_world(model, data), ViewerConfig())
    (col_lo, row_lo), (col_hi, row_hi) = expected.min(axis=0), expected.max(axis=0)
    assert row_hi - row_lo > 0.5 * SCREEN_H_PX  # the camera frames the robot large
    tol_px = 6
    assert cols.min() == pytest.approx(col_lo, abs=tol_px) and cols.max() == pytest.approx(col_hi, abs=tol_px)
    assert rows.min() == pytest.approx(row_lo, abs=tol_px) and rows.max() == pytest.approx(row_hi, abs=tol_px)
    torso_px = np.round(project_to_pixels(data.xpos[[model.body("torso_link").id]], ViewerConfig())[0]).astype(int)
    assert grey_px[torso_px[1], torso_px[0]]
