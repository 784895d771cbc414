"""The viser 3-D view: the watched session's map, trajectory, robot, particles and last scan.

``slam serve`` runs it beside the API on its own port (``SLAM_VISER_PORT``; off with
``SLAM_VISER_ENABLED=false``). A background thread polls the session manager a few times per
second and pushes changes to viser; the occupancy grid texture is re-encoded only when the
session's ``map_version`` changes, and at most once per ``MAP_MIN_INTERVAL_S``.

Scene layout (z up, metres, map frame):

- ``/map``: the occupancy grid as a textured plane at z = 0, lower-left corner at the grid origin.
- ``/walls``: occupied cells raised as short stacks of points, so walls read as walls in 3-D.
- ``/trajectory``: the best particle's path as line segments.
- ``/robot``: a coordinate frame at the latest pose (x forward, red).
- ``/particles`` and ``/scan``: point clouds of the particle cloud and the last scan end points.

viser is pinned (``viser==1.1.1``): its scene API changes between releases.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.sessions.manager import SessionManager
from server.sessions.session import SessionView
from slamcore.types import PoseEstimate

log = logging.getLogger(__name__)

UPDATE_HZ = 4.0
MAP_MIN_INTERVAL_S = 1.0
MAX_TEXTURE_SIDE = 2048  # cells; larger maps are subsampled for the texture
MAX_TRAJECTORY_POINTS = 4000
MAX_PARTICLES = 1000
NO_SESSION = "(none)"

# Same palette as the dashboard: unknown, free and occupied cells (RGB).
UNKNOWN_RGB = np.array([230, 234, 239], dtype=np.float32)
FREE_RGB = np.array([255, 255, 255], dtype=np.float32)
OCCUPIED_RGB = np.array([31, 44, 58], dtype=np.float32)
TRAJECTORY_RGB = (8, 145, 178)
PARTICLE_RGB = (109, 40, 217)
SCAN_RGB = (225, 29, 72)

Z_MAP, Z_TRAJECTORY, Z_PARTICLES, Z_SCAN, Z_ROBOT = 0.0, 0.03, 0.05, 0.12, 0.08
WALL_HEIGHTS_M = (0.1, 0.25, 0.4)  # occupied cells are raised as short walls of points
MAX_WALL_CELLS = 40000
OCCUPIED_THRESHOLD = 65  # ROS percent, as map_server's occupied_thresh 0.65


def grid_texture(ros_cells: np.ndarray, max_side: int = MAX_TEXTURE_SIDE) -> np.ndarray:
    """RGB uint8 image (rows top = highest y) of ROS int8 cells (row 0 = lowest y).

    Parameters
    ----------
    ros_cells : (H, W) int8, -1 unknown, 0..100 occupancy percent.
    max_side : larger grids are subsampled by an integer stride so neither side exceeds it.

    Returns
    -------
    (h, w, 3) uint8, flipped so that image row 0 is the top (largest y) of the map.
    """
    cells = np.asarray(ros_cells)
    stride = max(1, math.ceil(max(cells.shape) / max_side))
    cells = cells[::stride, ::stride]
    known = (cells >= 0) & (cells <= 100)
    p = np.clip(cells.astype(np.float32), 0.0, 100.0)[..., None] / 100.0
    rgb = FREE_RGB + (OCCUPIED_RGB - FREE_RGB) * p
    rgb = np.where(known[..., None], rgb, UNKNOWN_RGB)
    return np.ascontiguousarray(np.flipud(np.rint(rgb).astype(np.uint8)))


def wall_points(
    ros_cells: np.ndarray,
    resolution: float,
    origin: tuple[float, float],
    max_cells: int = MAX_WALL_CELLS,
) -> np.ndarray:
    """(k, 3) float32 points stacking each occupied cell's centre at ``WALL_HEIGHTS_M``.

    Cells at or above ``OCCUPIED_THRESHOLD`` count as occupied; more than ``max_cells`` of them
    are evenly subsampled.
    """
    rows, cols = np.nonzero(np.asarray(ros_cells) >= OCCUPIED_THRESHOLD)
    if rows.size > max_cells:
        keep = np.linspace(0, rows.size - 1, max_cells).astype(np.int64)
        rows, cols = rows[keep], cols[keep]
    x = origin[0] + (cols + 0.5) * resolution
    y = origin[1] + (rows + 0.5) * resolution
    layers = [np.column_stack([x, y, np.full(x.size, z)]) for z in WALL_HEIGHTS_M]
    return np.ascontiguousarray(np.concatenate(layers), dtype=np.float32)


def explored_extent(
    ros_cells: np.ndarray, resolution: float, origin: tuple[float, float]
) -> tuple[float, float, float]:
    """Centre (x, y) and larger side (m) of the known cells' bounding box (whole grid if none)."""
    cells = np.asarray(ros_cells)
    known_rows = np.flatnonzero((cells >= 0).any(axis=1))
    known_cols = np.flatnonzero((cells >= 0).any(axis=0))
    if known_rows.size == 0:
        known_rows = np.array([0, cells.shape[0] - 1])
        known_cols = np.array([0, cells.shape[1] - 1])
    x0 = origin[0] + known_cols[0] * resolution
    x1 = origin[0] + (known_cols[-1] + 1) * resolution
    y0 = origin[1] + known_rows[0] * resolution
    y1 = origin[1] + (known_rows[-1] + 1) * resolution
    return (x0 + x1) / 2.0, (y0 + y1) / 2.0, max(x1 - x0, y1 - y0)


def yaw_to_wxyz(theta: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``theta`` (rad) about +z."""
    return (math.cos(theta / 2.0), 0.0, 0.0, math.sin(theta / 2.0))


def trajectory_segments(
    trajectory: np.ndarray, max_points: int = MAX_TRAJECTORY_POINTS
) -> np.ndarray:
    """(n-1, 2, 3) float32 segments joining consecutive (x, y) of a (n, >=3) t,x,y,... array."""
    points = np.asarray(trajectory, dtype=np.float64)
    if points.ndim != 2 or points.shape[0] < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    if points.shape[0] > max_points:
        keep = np.unique(np.linspace(0, points.shape[0] - 1, max_points).astype(np.int64))
        points = points[keep]
    xyz = np.column_stack([points[:, 1], points[:, 2], np.full(points.shape[0], Z_TRAJECTORY)])
    return np.ascontiguousarray(np.stack([xyz[:-1], xyz[1:]], axis=1), dtype=np.float32)


def points_xyz(points: np.ndarray, z: float, limit: int) -> np.ndarray:
    """(m, 3) float32 points at height ``z`` from the x, y columns of a (m, >=2) array.

    Rows with a non-finite x or y are dropped; more than ``limit`` rows are evenly subsampled.
    """
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] < 2:
        return np.zeros((0, 3), dtype=np.float32)
    xy = array[:, :2]
    xy = xy[np.isfinite(xy).all(axis=1)]
    if xy.shape[0] > limit:
        xy = xy[np.linspace(0, xy.shape[0] - 1, limit).astype(np.int64)]
    return np.ascontiguousarray(np.column_stack([xy, np.full(xy.shape[0], z)]), dtype=np.float32)


@dataclass
class _Shown:
    """What the viser scene currently holds (for skipping redundant uploads, and for tests)."""

    session_id: str | None = None
    map_version: int = -1
    map_geometry: tuple | None = None
    map_uploaded_at: float = 0.0
    texture_shape: tuple[int, int] | None = None
    trajectory_points: int = 0
    trajectory_key: tuple | None = None
    particles: int = 0
    scan_points: int = 0
    robot: tuple[float, float, float] | None = None
    updates: int = 0
    errors: int = 0
    handles: dict[str, Any] = field(default_factory=dict)


class Viewer3D:
    """A viser server that mirrors one live session of a ``SessionManager``.

    Parameters
    ----------
    manager : object with ``list_sessions() -> list[Session]``; each session has ``id`` and
        ``view() -> SessionView`` (see ``server.sessions.session``).
    host, port : where viser listens. Port 0 lets viser pick; :attr:`port` tells which.
    update_hz : scene refresh rate (Hz).
    """

    def __init__(
        self,
        manager: SessionManager,
        host: str = "127.0.0.1",
        port: int = 8081,
        update_hz: float = UPDATE_HZ,
    ) -> None:
        self.manager = manager
        self.host = host
        self.requested_port = port
        self.update_period_s = 1.0 / max(0.1, float(update_hz))
        self.server: Any = None
        self._shown = _Shown()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._selected: str | None = None

    # ---- lifecycle ----

    def start(self) -> None:
        """Start viser and the update thread."""
        import viser  # optional and slow to import: only when the 3-D view starts

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        self.server.gui.configure_theme(
            control_width="medium",
            show_logo=False,
            show_share_button=False,
            brand_color=(14, 116, 144),
        )
        self.server.gui.set_panel_label("WardSLAM 3-D view")
        self.server.scene.set_up_direction("+z")
        self._build_gui()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="viewer3d", daemon=True)
        self._thread.start()
        log.info("3-D view at %s", self.url)

    def stop(self) -> None:
        """Stop the update thread and viser."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def port(self) -> int:
        return int(self.server.get_port()) if self.server is not None else self.requested_port

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        return f"http://{host}:{self.port}"

    def state(self) -> dict[str, Any]:
        """What the scene shows now: session, map version and size, counts, robot pose."""
        with self._lock:
            shown = self._shown
            return {
                "session_id": shown.session_id,
                "map_version": shown.map_version,
                "texture_shape": shown.texture_shape,
                "trajectory_points": shown.trajectory_points,
                "particles": shown.particles,
                "scan_points": shown.scan_points,
                "robot": shown.robot,
                "updates": shown.updates,
                "errors": shown.errors,
                "nodes": sorted(shown.handles),
            }

    # ---- GUI ----

    def _build_gui(self) -> None:
        gui = self.server.gui
        self._robot_dropdown = gui.add_dropdown("Robot", (NO_SESSION,), initial_value=NO_SESSION)
        self._show_particles = gui.add_checkbox("Particles", True)
        self._show_scan = gui.add_checkbox("Last scan", True)
        self._status_text = gui.add_markdown("Waiting for a session…")

        @self._robot_dropdown.on_update
        def _(_event: Any) -> None:
            value = self._robot_dropdown.value
            self._selected = None if value == NO_SESSION else value.split(" ", 1)[0]

        @self._show_particles.on_update
        def _(_event: Any) -> None:
            handle = self._shown.handles.get("/particles")
            if handle is not None:
                handle.visible = self._show_particles.value

        @self._show_scan.on_update
        def _(_event: Any) -> None:
            handle = self._shown.handles.get("/scan")
            if handle is not None:
                handle.visible = self._show_scan.value

    # ---- updates ----

    def _run(self) -> None:
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                self.update_once()
            except Exception:  # a bad snapshot must never kill the view
                self._shown.errors += 1
                log.exception("3-D view update failed")
            self._stop.wait(max(0.0, self.update_period_s - (time.monotonic() - started)))

    def _pick_session(self) -> Any:
        sessions = list(self.manager.list_sessions())
        labels = tuple(f"{s.id} ({getattr(s, 'robot_id', '')})" for s in sessions) or (NO_SESSION,)
        if tuple(self._robot_dropdown.options) != labels:
            self._robot_dropdown.options = labels
        by_id = {s.id: s for s in sessions}
        chosen = by_id.get(self._selected) if self._selected else None
        if chosen is None and sessions:
            running = [s for s in sessions if getattr(s, "status", "") in ("running", "resumed")]
            chosen = (running or sessions)[-1]
        if chosen is not None:
            label = next(label for label in labels if label.split(" ", 1)[0] == chosen.id)
            if self._robot_dropdown.value != label:
                self._robot_dropdown.value = label
        return chosen

    def update_once(self) -> None:
        """Push one refresh of the chosen session to the scene (called by the thread)."""
        if self.server is None:
            return
        session = self._pick_session()
        if session is None:
            self._clear()
            return
        view = session.view()
        with self._lock:
            if self._shown.session_id != view.id:
                self._clear_locked()
                self._shown.session_id = view.id
            self._update_map(view)
            self._update_trajectory(view.trajectory)
            self._update_robot(view.estimate)
            self._update_points(
                "/particles",
                view.particle_poses,
                Z_PARTICLES,
                PARTICLE_RGB,
                0.06,
                self._show_particles.value,
                MAX_PARTICLES,
                "particles",
            )
            self._update_points(
                "/scan",
                view.scan_world,
                Z_SCAN,
                SCAN_RGB,
                0.07,
                self._show_scan.value,
                20000,
                "scan_points",
            )
            self._shown.updates += 1
        self._status_text.content = (
            f"**{view.robot_id}** · {view.mode} · {view.status}  \n"
            f"map version {view.map_version} · {self._shown.trajectory_points} trajectory points"
        )

    def _update_map(self, view: SessionView) -> None:
        grid = view.grid
        shown = self._shown
        if grid is None or view.map_version == shown.map_version:
            return
        now = time.monotonic()
        if shown.map_version >= 0 and now - shown.map_uploaded_at < MAP_MIN_INTERVAL_S:
            return
        cells = grid.to_ros()
        image = grid_texture(cells)
        width_m = grid.width * grid.resolution
        height_m = grid.height * grid.resolution
        ox, oy = (float(v) for v in grid.origin)
        geometry = (grid.width, grid.height, float(grid.resolution), ox, oy)
        handle = shown.handles.get("/map")
        if handle is not None and geometry == shown.map_geometry:
            handle.image = image
        else:
            if handle is not None:
                handle.remove()
            shown.handles["/map"] = self.server.scene.add_image(
                "/map",
                image,
                render_width=width_m,
                render_height=height_m,
                format="png",
                cast_shadow=False,
                receive_shadow=False,
                position=(ox + width_m / 2.0, oy + height_m / 2.0, Z_MAP),
            )
            first_map = shown.map_geometry is None
            shown.map_geometry = geometry
            if first_map:
                self._aim_camera(*explored_extent(cells, float(grid.resolution), (ox, oy)))
        self._update_walls(wall_points(cells, float(grid.resolution), (ox, oy)), grid.resolution)
        shown.map_version = view.map_version
        shown.map_uploaded_at = now
        shown.texture_shape = (int(image.shape[0]), int(image.shape[1]))

    def _update_walls(self, points: np.ndarray, resolution: float) -> None:
        handle = self._shown.handles.pop("/walls", None)
        if handle is not None:
            handle.remove()
        if points.shape[0]:
            self._shown.handles["/walls"] = self.server.scene.add_point_cloud(
                "/walls",
                points,
                OCCUPIED_RGB.astype(np.uint8),
                point_size=1.2 * resolution,
                point_shape="square",
                point_shading="flat",
                precision="float32",
            )

    def _aim_camera(self, cx: float, cy: float, extent_m: float) -> None:
        """Look at the map centre from the south, high enough to see the whole map."""
        distance = max(5.0, 0.6 * extent_m)
        camera = self.server.initial_camera
        camera.look_at = (cx, cy, 0.0)
        camera.position = (cx, cy - 0.55 * distance, 0.85 * distance)
        camera.up = (0.0, 0.0, 1.0)
        # Clients already connected keep their own camera; move them once, to the new map.
        for client in self.server.get_clients().values():
            client.camera.look_at = camera.look_at
            client.camera.position = camera.position

    def _update_trajectory(self, trajectory: np.ndarray) -> None:
        segments = trajectory_segments(trajectory)
        shown = self._shown
        count = segments.shape[0] + 1 if segments.shape[0] else 0
        # The best particle's path can change anywhere after resampling: compare its ends too.
        key = (count, segments[0, 0].tobytes(), segments[-1, 1].tobytes()) if count else (0,)
        if key == shown.trajectory_key:
            return
        shown.trajectory_key = key
        handle = shown.handles.pop("/trajectory", None)
        if segments.shape[0] == 0:
            if handle is not None:
                handle.remove()
            shown.trajectory_points = 0
            return
        if handle is not None:
            handle.points = segments
            shown.handles["/trajectory"] = handle
        else:
            shown.handles["/trajectory"] = self.server.scene.add_line_segments(
                "/trajectory", segments, TRAJECTORY_RGB, thickness=3.0, thickness_units="screen"
            )
        shown.trajectory_points = count

    def _update_robot(self, estimate: PoseEstimate | None) -> None:
        if estimate is None:
            return
        pose = (float(estimate.x), float(estimate.y), float(estimate.theta))
        if not all(math.isfinite(v) for v in pose) or pose == self._shown.robot:
            return
        handle = self._shown.handles.get("/robot")
        position = (pose[0], pose[1], Z_ROBOT)
        if handle is None:
            self._shown.handles["/robot"] = self.server.scene.add_frame(
                "/robot",
                axes_length=0.6,
                axes_radius=0.035,
                position=position,
                wxyz=yaw_to_wxyz(pose[2]),
            )
        else:
            handle.position = position
            handle.wxyz = yaw_to_wxyz(pose[2])
        self._shown.robot = pose

    def _update_points(
        self,
        name: str,
        points: np.ndarray,
        z: float,
        rgb: tuple[int, int, int],
        size: float,
        visible: bool,
        limit: int,
        counter: str,
    ) -> None:
        xyz = points_xyz(points, z, limit)
        handle = self._shown.handles.get(name)
        if xyz.shape[0] == 0:
            if handle is not None:
                handle.remove()
                del self._shown.handles[name]
            setattr(self._shown, counter, 0)
            return
        if handle is None:
            self._shown.handles[name] = self.server.scene.add_point_cloud(
                name,
                xyz,
                rgb,
                point_size=size,
                point_shape="circle",
                point_shading="flat",
                precision="float32",
                visible=visible,
            )
        else:
            handle.points = xyz
        setattr(self._shown, counter, int(xyz.shape[0]))

    def _clear(self) -> None:
        with self._lock:
            self._clear_locked()

    def _clear_locked(self) -> None:
        for handle in self._shown.handles.values():
            handle.remove()
        self._shown = _Shown(updates=self._shown.updates, errors=self._shown.errors)
