"""Meshcat drawing of any compiled MuJoCo scene: a live view and a self-contained HTML recording.

Every visible geom (group 0/1/2, alpha > 0) of an `mujoco.MjModel` becomes one meshcat object,
made once; each frame only the transforms are sent (from `data.geom_xpos` / `data.geom_xmat`).
Force vectors are drawn as arrows (cylinder shaft + cone head) whose length is proportional to
the force. `MeshcatViewer` sends the transforms to a live meshcat server; `Recorder` writes them
into a `meshcat.animation.Animation` and saves a page that plays without any server or network.

What is drawn (geoms, colours, arrow and geom poses) is `viz.scene_geometry`'s. Both share
`_SceneDrawer`: the scene tree is built by `_build_geoms` / `_ensure_arrow`, and the
per-frame state is the list of `NodePose`s returned by `scene_poses` -- the live view and the
recorder differ only in where they write those poses. Both start their own meshcat server
(`viz.meshcat_server`), which listens on 127.0.0.1 only.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import mujoco
import numpy as np
import zmq

with warnings.catch_warnings():  # meshcat 0.3.2 imports the deprecated zmq.eventloop.ioloop
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat
    import meshcat.animation
    import meshcat.geometry as mg
    import meshcat.transformations as mtf
    import meshcat.visualizer

from hybrid_cola.viz import meshcat_server
from hybrid_cola.viz.scene_geometry import (
    ROOT,
    ArrowSpec,
    NodePose,
    ViewerConfig,
    arrow_poses,
    drawn_geom_ids,
    geom_geometry,
    geom_path,
    geom_poses,
    geom_rgba,
    rgba_to_hex,
    z_cylinder,
)

__all__ = ["MeshcatViewer", "Recorder", "ViewerConfig", "ArrowSpec"]

class _LocalServerWindow(meshcat.visualizer.ViewerWindow):
    """meshcat's ViewerWindow on a server started by `meshcat_server.start_server`.

    The URLs are known from the server's output, so, unlike ViewerWindow's own constructor, it
    asks the server for nothing and opens one ZMQ REQ socket.
    """

    def __init__(self, server_proc, zmq_url: str, web_url: str):  # ViewerWindow.__init__ is not called
        self.server_proc = server_proc
        self.zmq_url = zmq_url
        self.web_url = web_url
        self.connect_zmq()


class _SceneDrawer:
    """Owns a meshcat Visualizer (and its server subprocess when it started one) and the scene tree.

    Subclasses decide where the per-frame `NodePose`s go (`MeshcatViewer`: to the server,
    `Recorder`: into an animation).
    """

    def __init__(self, model: mujoco.MjModel, cfg: ViewerConfig, zmq_url: str | None, quiet: bool):
        self.model = model
        self.cfg = cfg
        self._server_proc = None
        if zmq_url is None:  # our own server, bound to 127.0.0.1 only (meshcat's binds 0.0.0.0 and ::)
            self._server_proc, zmq_url, web_url = meshcat_server.start_server(cfg.server_timeout_s)
            try:
                self.vis = meshcat.Visualizer(window=_LocalServerWindow(self._server_proc, zmq_url, web_url))
            except BaseException:
                meshcat_server.stop_server(self._server_proc)
                raise
            if not quiet:
                print(f"meshcat view at {web_url}")
        else:
            out = io.StringIO()
            with contextlib.redirect_stdout(out) if quiet else contextlib.nullcontext():
                self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        sock = self.vis.window.zmq_socket
        timeout_ms = int(1000 * cfg.server_timeout_s)
        sock.setsockopt(zmq.RCVTIMEO, timeout_ms)
        sock.setsockopt(zmq.SNDTIMEO, timeout_ms)
        sock.setsockopt(zmq.LINGER, 0)
        self.geom_ids = drawn_geom_ids(model, cfg)
        self._arrows: set[str] = set()
        self._closed = False
        try:
            self._build_scene()
        except BaseException:
            self.close()
            raise

    @property
    def url(self) -> str:
        """URL of the meshcat page served on 127.0.0.1."""
        return self.vis.url()

    def _build_scene(self) -> None:
        self.vis[ROOT].delete()
        for g in self.geom_ids:
            rgba = geom_rgba(self.model, g, self.cfg)
            material = mg.MeshPhongMaterial(color=rgba_to_hex(rgba), opacity=float(rgba[3]))
            self.vis[geom_path(self.model, g)].set_object(geom_geometry(self.model, g, self.cfg), material)
        self.vis["/Grid"].set_property("visible", self.cfg.show_grid)
        self.vis["/Axes"].set_property("visible", False)
        self._set_camera()

    def _set_camera(self) -> None:
        """Camera at `cfg.camera_position_world_m` orbiting `cfg.camera_target_world_m`.

        Meshcat's orbit controls look at the world origin of the page, so the whole scene (under
        ROOT) is shifted by -target, and the camera (in meshcat's y-up "rotated" frame) is placed
        at position - target.
        """
        target = np.asarray(self.cfg.camera_target_world_m, dtype=float)
        self.vis[ROOT].set_transform(mtf.translation_matrix(-target))
        x, y, z = np.asarray(self.cfg.camera_position_world_m, dtype=float) - target
        self.vis["/Cameras/default"].set_transform(np.eye(4))
        self.vis["/Cameras/default/rotated/<object>"].set_property("position", [float(x), float(z), float(-y)])

    def _ensure_arrow(self, name: str) -> None:
        """Create the shaft and head objects of arrow `name` the first time it is drawn."""
        if name in self._arrows:
            return
        self._arrows.add(name)
        cfg = self.cfg
        material = mg.MeshPhongMaterial(color=rgba_to_hex(cfg.arrow_rgba), opacity=float(cfg.arrow_rgba[3]))
        base = f"{ROOT}/arrows/{name}"
        self.vis[f"{base}/shaft"].set_object(
            z_cylinder(1.0, cfg.arrow_shaft_radius_m, cfg.arrow_shaft_radius_m, z_offset_m=0.5), material)
        self.vis[f"{base}/head"].set_object(
            z_cylinder(cfg.arrow_head_length_m, 0.0, cfg.arrow_head_radius_m, z_offset_m=0.5 * cfg.arrow_head_length_m),
            material)
        self._on_new_arrow(name)

    def _on_new_arrow(self, name: str) -> None:
        """Hook for subclasses (the recorder hides a new arrow in the frames recorded before it)."""

    def scene_poses(self, data: mujoco.MjData, arrows: Mapping[str, ArrowSpec] | None) -> list[NodePose]:
        """All node poses of one frame: every drawn geom, every arrow (known arrows missing from
        `arrows` are hidden). Creates the objects of arrows seen for the first time."""
        arrows = dict(arrows or {})
        for name in arrows:
            self._ensure_arrow(name)
        poses = geom_poses(self.model, data, self.geom_ids)
        for name in sorted(self._arrows):
            origin, force = arrows.get(name, (np.zeros(3), np.zeros(3)))
            poses.extend(arrow_poses(name, origin, force, self.cfg.arrow_scale_m_per_N, self.cfg))
        return poses

    def _send_static(self, poses: Sequence[NodePose]) -> None:
        for pose in poses:
            self.vis[pose.path].set_transform(pose.matrix())

    def close(self) -> None:
        """Close the zmq socket and stop the meshcat server subprocess if this object started it."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            self.vis.window.zmq_socket.close(linger=0)
        if self._server_proc is not None:
            meshcat_server.stop_server(self._server_proc)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class MeshcatViewer(_SceneDrawer):
    """Live meshcat view of a MuJoCo scene.

    Starts a meshcat server (`viz.meshcat_server`: web page and ZMQ socket on 127.0.0.1 only; its
    URL is printed and in `.url`) unless `zmq_url` names a running one. Call `update(data, arrows)`
    after each `mj_step` / `mj_forward`. Use as a context manager or call `close()` to stop the server.
    """

    def __init__(self, model: mujoco.MjModel, zmq_url: str | None = None, open_browser: bool = False,
                 cfg: ViewerConfig = ViewerConfig()):
        super().__init__(model, cfg, zmq_url, quiet=False)
        if open_browser:
            self.vis.open()

    def update(self, data: mujoco.MjData, arrows: Mapping[str, ArrowSpec] | None = None) -> None:
        """Move every drawn geom to its pose in `data`; draw `arrows` {name: (origin_world_m (3,),
        force_world_N (3,))} with `cfg.arrow_scale_m_per_N`; arrows drawn before but missing now are hidden."""
        self._send_static(self.scene_poses(data, arrows))

    def set_force_arrow(self, name: str, origin_world: Sequence[float], force_world_N: Sequence[float],
                        scale_m_per_N: float = 0.01) -> None:
        """Draw (or move) one force arrow: from `origin_world` (3,) m along `force_world_N` (3,) N,
        length |force| * scale_m_per_N. A zero force hides it."""
        self._ensure_arrow(name)
        self._send_static(arrow_poses(name, origin_world, force_world_N, scale_m_per_N, self.cfg))


class Recorder(_SceneDrawer):
    """Records a MuJoCo scene into a meshcat animation and saves it as one self-contained HTML page.

    At most `fps` frames per second of simulation time are kept: a frame is recorded when
    round((t_s - t_first_s) * fps) is past the last recorded frame index, others are skipped.
    Needs no browser; the meshcat server subprocess only holds the scene (call `close()` or use
    a context manager).
    """

    def __init__(self, model: mujoco.MjModel, fps: float = 25.0, cfg: ViewerConfig = ViewerConfig()):
        if not fps > 0:
            raise ValueError(f"Recorder fps must be > 0, got {fps}")
        self.fps = float(fps)
        self.animation = meshcat.animation.Animation(default_framerate=self.fps)
        self.frame_indices: list[int] = []
        self._t_first_s: float | None = None
        self._last_poses: list[NodePose] = []
        super().__init__(model, cfg, zmq_url=None, quiet=True)

    @property
    def n_frames(self) -> int:
        """Number of recorded frames."""
        return len(self.frame_indices)

    def frame_index(self, t_s: float) -> int:
        """Animation frame index of simulation time `t_s` (s): round((t_s - t_first_s) * fps)."""
        t0 = t_s if self._t_first_s is None else self._t_first_s
        return int(math.floor((t_s - t0) * self.fps + 0.5))

    def add_frame(self, data: mujoco.MjData, t_s: float, arrows: Mapping[str, ArrowSpec] | None = None) -> bool:
        """Record the scene at simulation time `t_s` (s) unless this frame slot is already taken.

        Args:
            data: MuJoCo data after mj_forward / mj_step (geom_xpos, geom_xmat are read).
            t_s: simulation time (a time that maps to an already recorded frame is skipped).
            arrows: {name: (origin_world_m (3,), force_world_N (3,))} force arrows of this frame.

        Returns:
            True if the frame was recorded, False if it was skipped (too soon after the last one).
        """
        frame = self.frame_index(t_s)
        if self.frame_indices and frame <= self.frame_indices[-1]:
            return False
        if self._t_first_s is None:
            self._t_first_s = float(t_s)
        self.frame_indices.append(frame)
        poses = self.scene_poses(data, arrows)
        self._write_frame(frame, poses)
        self._last_poses = poses
        return True

    def _write_frame(self, frame: int, poses: Sequence[NodePose]) -> None:
        for pose in poses:
            fv = self.animation.at_frame(self.vis, frame)[pose.path]
            fv.set_transform(pose.T_parent_node)
            fv.set_property("scale", "vector3", [float(s) for s in pose.scale])

    def _on_new_arrow(self, name: str) -> None:
        # Without keys before its first appearance, three.js would show the arrow from frame 0.
        hidden = arrow_poses(name, np.zeros(3), np.zeros(3), self.cfg.arrow_scale_m_per_N, self.cfg)
        for frame in self.frame_indices[:-1]:
            self._write_frame(frame, hidden)

    def save_html(self, path: str | Path) -> Path:
        """Write the recording as one HTML page (meshcat's viewer script and the scene inlined).

        The page shows the last recorded frame and plays the animation once on load.

        Returns:
            The path written.
        """
        if not self.frame_indices:
            raise ValueError("Recorder.save_html: no frame recorded")
        self._send_static(self._last_poses)
        self.vis.set_animation(self.animation, play=True, repetitions=1)
        html = self.vis.static_html()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        from hybrid_cola.atomic_io import write_text_atomic  # tmp file, fsync, os.replace

        return write_text_atomic(path, html)
