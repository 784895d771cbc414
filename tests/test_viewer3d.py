"""The viser 3-D view: texture and geometry helpers against slow references, and a real viser
server whose scene (as a newly connecting client would receive it) holds the map."""

from __future__ import annotations

import math
import socket
import time

import httpx
import numpy as np
import pytest

from server.features.viewer3d import (
    FREE_RGB,
    OCCUPIED_RGB,
    UNKNOWN_RGB,
    Viewer3D,
    explored_extent,
    grid_texture,
    points_xyz,
    trajectory_segments,
    wall_points,
    yaw_to_wxyz,
)
from server.sessions.session import SessionView
from slamcore.grid import OccupancyGrid
from slamcore.types import PoseEstimate


def slow_texture(cells: np.ndarray) -> np.ndarray:
    height, width = cells.shape
    image = np.zeros((height, width, 3), dtype=np.uint8)
    for row in range(height):
        for col in range(width):
            value = int(cells[row, col])
            if 0 <= value <= 100:
                rgb = FREE_RGB + (OCCUPIED_RGB - FREE_RGB) * (value / 100.0)
            else:
                rgb = UNKNOWN_RGB
            image[height - 1 - row, col] = np.rint(rgb).astype(np.uint8)
    return image


def test_grid_texture_matches_slow_reference_and_puts_row_zero_at_the_bottom():
    rng = np.random.default_rng(3)
    cells = rng.integers(-1, 101, size=(13, 17)).astype(np.int8)
    cells[0, 0] = 100  # lowest-y, lowest-x cell: bottom-left pixel of the image
    texture = grid_texture(cells)
    assert texture.dtype == np.uint8 and texture.shape == (13, 17, 3)
    np.testing.assert_array_equal(texture, slow_texture(cells))
    np.testing.assert_array_equal(texture[-1, 0], OCCUPIED_RGB.astype(np.uint8))


def test_grid_texture_treats_out_of_range_values_as_unknown():
    cells = np.array([[-1, -128, 101, 127]], dtype=np.int8)
    texture = grid_texture(cells)
    assert (texture == UNKNOWN_RGB.astype(np.uint8)).all()


def test_grid_texture_subsamples_maps_larger_than_the_texture_limit():
    cells = np.zeros((300, 90), dtype=np.int8)
    texture = grid_texture(cells, max_side=100)
    assert max(texture.shape[:2]) <= 100
    assert texture.shape[:2] == (100, 30)


def test_trajectory_segments_join_consecutive_points():
    trajectory = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0], [2.0, 1.0, 2.0, 0.0]])
    segments = trajectory_segments(trajectory)
    assert segments.shape == (2, 2, 3) and segments.dtype == np.float32
    np.testing.assert_allclose(segments[0, :, :2], [[0, 0], [1, 0]])
    np.testing.assert_allclose(segments[1, :, :2], [[1, 0], [1, 2]])


@pytest.mark.parametrize("rows", [0, 1])
def test_trajectory_segments_of_fewer_than_two_points_are_empty(rows):
    assert trajectory_segments(np.zeros((rows, 4))).shape == (0, 2, 3)


def test_trajectory_segments_subsample_long_paths_and_keep_the_ends():
    trajectory = np.column_stack(
        [np.arange(10000.0), np.arange(10000.0), np.zeros(10000), np.zeros(10000)]
    )
    segments = trajectory_segments(trajectory, max_points=100)
    assert segments.shape[0] == 99
    assert segments[0, 0, 0] == 0.0 and segments[-1, 1, 0] == 9999.0


def test_points_xyz_drops_non_finite_rows_and_sets_height():
    points = np.array([[1.0, 2.0], [np.nan, 0.0], [np.inf, 1.0], [3.0, 4.0]])
    xyz = points_xyz(points, 0.5, limit=10)
    np.testing.assert_allclose(xyz, [[1, 2, 0.5], [3, 4, 0.5]])
    assert points_xyz(np.zeros((0, 2)), 0.0, 10).shape == (0, 3)
    assert points_xyz(np.zeros((5, 1)), 0.0, 10).shape == (0, 3)


def test_wall_points_stack_occupied_cell_centres():
    cells = np.full((4, 5), -1, dtype=np.int8)
    cells[1, 2] = 100
    cells[3, 0] = 64  # below the occupied threshold
    points = wall_points(cells, 0.5, (10.0, 20.0))
    assert points.shape == (3, 3)
    np.testing.assert_allclose(points[:, :2], [[11.25, 20.75]] * 3)
    assert len(set(points[:, 2].tolist())) == 3
    assert wall_points(np.zeros((3, 3), np.int8), 0.1, (0.0, 0.0)).shape == (0, 3)


def test_wall_points_subsample_large_maps():
    cells = np.full((100, 100), 100, dtype=np.int8)
    assert wall_points(cells, 0.1, (0.0, 0.0), max_cells=50).shape == (150, 3)


def test_explored_extent_bounds_the_known_cells():
    cells = np.full((10, 20), -1, dtype=np.int8)
    cells[2:4, 5:15] = 0
    cx, cy, side = explored_extent(cells, 0.5, (1.0, 2.0))
    assert (cx, cy, side) == pytest.approx((1.0 + 5.0, 2.0 + 1.5, 5.0))
    unknown = np.full((4, 6), -1, dtype=np.int8)
    assert explored_extent(unknown, 1.0, (0.0, 0.0)) == pytest.approx((3.0, 2.0, 6.0))


def test_yaw_to_wxyz_rotates_x_axis_to_heading():
    w, x, y, z = yaw_to_wxyz(math.pi / 2)
    # Rotating (1, 0, 0) by the quaternion gives (1 - 2z^2, 2wz, 0) for a pure-z rotation.
    assert (x, y) == (0.0, 0.0)
    np.testing.assert_allclose([1 - 2 * z * z, 2 * w * z], [0.0, 1.0], atol=1e-12)


# ---- a real viser server ----------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class OneSession:
    """The manager surface the viewer uses, serving one session's changing snapshots."""

    def __init__(self) -> None:
        self.id = "s-test"
        self.robot_id = "ward3"
        self.status = "running"
        self.snapshot: SessionView | None = None

    def list_sessions(self):
        return [self] if self.snapshot is not None else []

    def view(self) -> SessionView:
        assert self.snapshot is not None
        return self.snapshot


def make_view(version: int, x: float, cells: np.ndarray, theta: float = 0.3) -> SessionView:
    grid = OccupancyGrid.from_ros(cells, 0.1, (-2.0, -1.0))
    estimate = PoseEstimate(
        timestamp=float(version),
        x=x,
        y=0.5,
        theta=theta,
        covariance=np.eye(3) * 0.01,
        n_effective=10.0,
        updated=True,
        match_score=0.8,
        elapsed_s=0.01,
    )
    trajectory = np.column_stack(
        [np.arange(5.0), np.linspace(0, x, 5), np.full(5, 0.5), np.zeros(5)]
    )
    rng = np.random.default_rng(version)
    return SessionView(
        id="s-test",
        robot_id="ward3",
        mode="mapping",
        status="running",
        map_version=version,
        grid=grid,
        estimate=estimate,
        trajectory=trajectory,
        particle_poses=rng.normal([x, 0.5, theta], 0.05, size=(20, 3)),
        particle_weights=np.full(20, 0.05),
        scan_world=np.array([[x + 1.0, 0.5], [x, 1.5], [np.nan, 0.0]]),
    )


def scene_messages(viewer: Viewer3D) -> dict[str, dict[str, dict]]:
    """Scene messages a newly connecting viser client would be sent: node name -> type -> body."""
    serializer = viewer.server.get_scene_serializer()
    messages: dict[str, dict[str, dict]] = {}
    for _, message in serializer._messages:  # viser==1.1.1 is pinned
        name = message.get("name")
        if name:
            messages.setdefault(name, {})[message["type"]] = message
    serializer.serialize()
    return messages


@pytest.fixture
def viewer():
    manager = OneSession()
    instance = Viewer3D(manager, host="127.0.0.1", port=free_port(), update_hz=20)
    instance.start()
    instance.manager_stub = manager
    yield instance
    instance.stop()


def wait_for(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_viewer_page_answers_and_its_scene_has_map_trajectory_robot_and_points(viewer):
    cells = np.full((40, 60), -1, dtype=np.int8)
    cells[10:30, 10:50] = 0
    cells[10, 10:50] = 100
    viewer.manager_stub.snapshot = make_view(3, 1.0, cells)
    assert wait_for(lambda: viewer.state()["map_version"] == 3)
    state = viewer.state()
    assert state["texture_shape"] == (40, 60)
    assert state["robot"] == pytest.approx((1.0, 0.5, 0.3))
    assert state["particles"] == 20 and state["scan_points"] == 2
    assert state["trajectory_points"] == 5

    page = httpx.get(viewer.url, timeout=5.0)
    assert page.status_code == 200 and "<html" in page.text.lower()

    messages = scene_messages(viewer)
    props = messages["/map"]["ImageMessage"]["props"]
    assert props["render_width"] == pytest.approx(6.0) and props["render_height"] == pytest.approx(
        4.0
    )
    assert {"/trajectory", "/robot", "/particles", "/scan", "/walls"} <= set(messages)


def test_viewer_reuploads_the_texture_only_when_the_map_version_changes(viewer):
    cells = np.zeros((20, 20), dtype=np.int8)
    viewer.manager_stub.snapshot = make_view(1, 0.0, cells)
    assert wait_for(lambda: viewer.state()["map_version"] == 1)
    uploaded = viewer._shown.map_uploaded_at
    viewer.manager_stub.snapshot = make_view(1, 0.5, cells)  # robot moves, same map version
    assert wait_for(lambda: viewer.state()["robot"][0] == pytest.approx(0.5))
    assert viewer._shown.map_uploaded_at == uploaded
    viewer.manager_stub.snapshot = make_view(2, 0.6, cells)
    assert wait_for(lambda: viewer.state()["map_version"] == 2, timeout=5.0)
    assert viewer._shown.map_uploaded_at > uploaded


def test_viewer_survives_a_snapshot_without_map_pose_or_points(viewer):
    empty = SessionView(
        id="s-test",
        robot_id="ward3",
        mode="mapping",
        status="starting",
        map_version=0,
        grid=None,
        estimate=None,
        trajectory=np.zeros((0, 4)),
        particle_poses=np.zeros((0, 3)),
        particle_weights=np.zeros(0),
        scan_world=np.zeros((0, 2)),
    )
    viewer.manager_stub.snapshot = empty
    assert wait_for(lambda: viewer.state()["updates"] >= 3)
    state = viewer.state()
    assert state["errors"] == 0 and state["map_version"] == -1 and state["nodes"] == []
