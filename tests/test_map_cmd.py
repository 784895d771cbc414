"""``slam map LOG``: maps built from the poses stored in a log are sharp and land in place."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import typer
from PIL import Image
from typer.testing import CliRunner

from slamcore.cli import app, map_cmds
from slamcore.grid import OccupancyGrid, load_ros_map
from slamcore.io.carmen import CarmenWriter, flaser_geometry
from slamcore.types import LaserScan, Odometry, Pose2D

# A 6 m x 4 m room with a 0.6 m square pillar: wall segments (x0, y0, x1, y1) in metres.
ROOM = np.array(
    [
        (0.0, 0.0, 6.0, 0.0), (6.0, 0.0, 6.0, 4.0), (6.0, 4.0, 0.0, 4.0), (0.0, 4.0, 0.0, 0.0),
        (2.7, 1.7, 3.3, 1.7), (3.3, 1.7, 3.3, 2.3), (3.3, 2.3, 2.7, 2.3), (2.7, 2.3, 2.7, 1.7),
    ]
)  # fmt: skip
ODOM_OFFSET = (0.5, -0.25)


def cast(pose: Pose2D, angles: np.ndarray) -> np.ndarray:
    """Exact ranges from ``pose`` along world ``angles`` to the nearest wall (inf if none)."""
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x0, y0, x1, y1 = (ROOM[:, k][None, :] for k in range(4))
    ex, ey = x1 - x0, y1 - y0
    denominator = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - pose.x) * ey - (y0 - pose.y) * ex) / denominator
        u = ((x0 - pose.x) * dy - (y0 - pose.y) * dx) / denominator
    t = np.where((np.abs(denominator) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    return t.min(axis=1)


def route() -> list[Pose2D]:
    """A loop around the pillar, facing along the direction of travel."""
    poses = []
    for k in range(48):
        phi = 2 * math.pi * k / 48
        poses.append(
            Pose2D(3.0 + 1.9 * math.cos(phi), 2.0 + 1.2 * math.sin(phi), phi + math.pi / 2)
        )
    return poses


def write_room_log(path: Path, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    angle_min, increment = flaser_geometry(180)
    beam_angles = angle_min + increment * np.arange(180)
    with CarmenWriter(path, header_comments=["synthetic room for tests"]) as log:
        for k, pose in enumerate(route()):
            ranges = cast(pose, pose.theta + beam_angles) + rng.normal(0.0, 0.01, 180)
            ranges[rng.random(180) < 0.03] = np.inf  # dropouts read as no return
            scan = LaserScan.create(float(k), ranges, angle_min, increment, 0.0, 81.83)
            odom = Pose2D(pose.x + ODOM_OFFSET[0], pose.y + ODOM_OFFSET[1], pose.theta)
            log.write_odometry(Odometry.create(float(k), odom.x, odom.y, odom.theta))
            log.write_laser(scan, logged_pose=pose, odom_pose=odom)


def distance_to_walls(x: np.ndarray, y: np.ndarray, shift=(0.0, 0.0)) -> np.ndarray:
    x0, y0 = ROOM[:, 0] + shift[0], ROOM[:, 1] + shift[1]
    ex, ey = ROOM[:, 2] - ROOM[:, 0], ROOM[:, 3] - ROOM[:, 1]
    px, py = x[:, None] - x0, y[:, None] - y0
    t = np.clip((px * ex + py * ey) / (ex**2 + ey**2), 0.0, 1.0)
    return np.hypot(px - t * ex, py - t * ey).min(axis=1)


def wall_coverage(grid: OccupancyGrid, shift=(0.0, 0.0)) -> float:
    """Share of points every 2 cm along the walls with an occupied cell within one cell."""
    occupied = grid.occupied(0.65)
    near = occupied.copy()
    for d_row in (-1, 0, 1):
        for d_col in (-1, 0, 1):
            near |= np.roll(np.roll(occupied, d_row, axis=0), d_col, axis=1)
    points = []
    for x0, y0, x1, y1 in ROOM:
        n = int(math.hypot(x1 - x0, y1 - y0) / 0.02)
        s = np.linspace(0.0, 1.0, n)
        points.append(np.column_stack((x0 + s * (x1 - x0), y0 + s * (y1 - y0))))
    xy = np.vstack(points) + shift
    col, row = grid.world_to_cell(xy[:, 0], xy[:, 1])
    inside = (col >= 0) & (col < grid.width) & (row >= 0) & (row < grid.height)
    return float(np.mean(np.where(inside, near[row.clip(0, grid.height - 1),
                                            col.clip(0, grid.width - 1)], False)))  # fmt: skip


def cli() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def main() -> None:
        """Test app holding only ``map``."""

    map_cmds.register(app)
    return app


@pytest.fixture(scope="module")
def room_log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("room") / "room.log"
    write_room_log(path)
    return path


def run_map(*args: str):
    return CliRunner().invoke(cli(), ["map", *args])


def test_map_of_a_known_room_is_sharp_and_in_place(room_log, tmp_path):
    out = tmp_path / "maps" / "room.yaml"
    result = run_map(str(room_log), "--out", str(out), "--max-clear-range", "3")
    assert result.exit_code == 0, result.output
    assert "48 scans" in result.output
    for suffix in (".yaml", ".pgm", ".png"):
        assert out.with_suffix(suffix).is_file()
    grid = load_ros_map(out)
    assert grid.resolution == 0.05
    rows, cols = np.nonzero(grid.to_ros() == 100)
    x, y = grid.cell_to_world(cols, rows)
    distance = distance_to_walls(x, y)
    # Exact poses and 1 cm range noise: every wall cell within 1.5 cells of a true wall.
    assert np.percentile(distance, 99) <= 0.075
    assert distance.max() <= 0.1
    assert wall_coverage(grid) >= 0.95
    # Free space inside the room is seen as free, the pillar's inside stays unknown.
    ros = grid.to_ros()
    c, r = grid.world_to_cell(1.0, 1.0)
    assert ros[r, c] == 0
    c, r = grid.world_to_cell(3.0, 2.0)
    assert ros[r, c] == -1


def test_map_from_odometry_poses_uses_the_odom_fields(room_log, tmp_path):
    out = tmp_path / "odom.yaml"
    result = run_map(str(room_log), "--out", str(out), "--pose", "odom", "--quiet")
    assert result.exit_code == 0, result.output
    grid = load_ros_map(out)
    rows, cols = np.nonzero(grid.to_ros() == 100)
    x, y = grid.cell_to_world(cols, rows)
    assert np.percentile(distance_to_walls(x, y, shift=ODOM_OFFSET), 99) <= 0.075
    assert wall_coverage(grid, shift=ODOM_OFFSET) >= 0.95
    assert wall_coverage(grid) < 0.2


def test_map_resolution_and_png_options(room_log, tmp_path):
    png = tmp_path / "pictures" / "room.png"
    args = ["--out", str(tmp_path / "m.yaml"), "--resolution", "0.1", "--png", str(png), "-q"]
    result = run_map(str(room_log), *args)
    assert result.exit_code == 0, result.output
    grid = load_ros_map(tmp_path / "m.yaml")
    assert grid.resolution == 0.1 and 60 <= grid.width <= 90
    assert png.is_file() and not (tmp_path / "m.png").exists()
    assert Image.open(png).size == (grid.width, grid.height)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.log", "--out", "{out}"], "no such file"),
        (["{log}", "--out", "{out}", "--resolution", "0"], "--resolution must be > 0"),
        (["{log}", "--out", "map.png"], "must name a .yaml file"),
        (["{odom_only}", "--out", "{out}"], "no laser scan"),
    ],
)
def test_map_errors_are_one_clear_line(room_log, tmp_path, args, message):
    odom_only = tmp_path / "odom_only.log"
    with CarmenWriter(odom_only) as log:
        log.write_odometry(Odometry.create(0.0, 0.0, 0.0, 0.0))
    out = tmp_path / "x.yaml"
    result = run_map(*(a.format(log=room_log, odom_only=odom_only, out=out) for a in args))
    assert result.exit_code == 1
    assert message in result.output
    assert "Traceback" not in result.output and not out.exists()


def test_intel_map_from_logged_poses_is_consistent(datasets, tmp_path):
    """GMapping's corrected poses give a map on which the scans' own end points land."""
    log = datasets / "intel" / "intel-910-rawodom.clf"
    grid, poses = map_cmds.build_map(log, progress=False)
    assert len(poses) == 910
    occupied = grid.occupied(0.65)
    total = on_wall = 0
    for pose, scan, _ in map_cmds.read_laser_records(log, map_cmds.PoseSource.logged):
        valid = scan.valid_mask()
        angles = scan.angles()[valid] + pose.theta
        ranges = scan.ranges[valid]
        col, row = grid.world_to_cell(pose.x + ranges * np.cos(angles),
                                      pose.y + ranges * np.sin(angles))  # fmt: skip
        total += col.size
        on_wall += int(np.count_nonzero(occupied[row, col]))
    # Measured 0.82 with the logged poses (0.14 with raw odometry): see docs/benchmarks.md.
    assert on_wall / total > 0.75
    yaml_path = tmp_path / "intel.yaml"
    result = run_map(str(log), "--out", str(yaml_path), "-q")
    assert result.exit_code == 0, result.output
    np.testing.assert_array_equal(
        load_ros_map(yaml_path).to_ros() == 100, grid.cropped(margin=10).to_ros() >= 65
    )


def test_map_is_a_command_of_the_slam_app():
    result = CliRunner().invoke(app, ["map", "--help"])
    assert result.exit_code == 0
    assert "--pose" in result.output and "--resolution" in result.output
