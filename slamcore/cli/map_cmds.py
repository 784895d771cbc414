"""``slam map LOG``: build an occupancy grid from the poses recorded in a log."""

from __future__ import annotations

import gzip
import time
from enum import StrEnum
from pathlib import Path

import numpy as np
import typer

from slamcore.cli.common import console, fail, friendly_errors, progress_bar
from slamcore.grid import OccupancyGrid, save_png, save_ros_map
from slamcore.io.carmen import read_log


class PoseSource(StrEnum):
    """Which pose of a laser record places the scan."""

    logged = "logged"
    odom = "odom"


def _count_lines(path: Path) -> int:
    opener = gzip.open if path.name.endswith(".gz") else open
    count = 0
    with opener(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            count += block.count(b"\n")
    return max(count, 1)


def read_laser_records(log: Path, pose: PoseSource = PoseSource.logged):
    """Yield ``(laser_pose, scan, line)`` for each laser record of ``log`` that has the pose."""
    for record in read_log(log):
        if record.kind != "laser":
            continue
        laser_pose = record.logged_pose if pose is PoseSource.logged else record.odom_pose
        if laser_pose is not None:
            # FLASER poses are laser poses in the shared logs (the laser sits at the base).
            yield laser_pose, record.message, record.line


def build_map(
    log: Path,
    resolution: float = 0.05,
    pose: PoseSource = PoseSource.logged,
    max_clear_range: float | None = None,
    usable_range: float | None = None,
    progress: bool = True,
):
    """Integrate every laser scan of ``log`` at its logged (or odometry) pose.

    Returns ``(grid, trajectory)``: the :class:`~slamcore.grid.OccupancyGrid` and the (n, 3)
    array of laser poses used. Raises ``ValueError`` if no scan carries the chosen pose.
    """
    grid = OccupancyGrid(resolution=resolution)
    poses: list[tuple[float, float, float]] = []
    total = _count_lines(log) if progress else 1
    bar = progress_bar(transient=False)
    task = bar.add_task("mapping", total=total, rate="0 scans")
    with bar if progress else _NullContext():
        for laser_pose, scan, line in read_laser_records(log, pose):
            grid.insert_scan(laser_pose, scan, max_clear_range, usable_range=usable_range)
            poses.append((laser_pose.x, laser_pose.y, laser_pose.theta))
            if progress and len(poses) % 25 == 0:
                bar.update(task, completed=line, rate=f"{len(poses)} scans")
        if progress:
            bar.update(task, completed=total, rate=f"{len(poses)} scans")
    if not poses:
        raise ValueError(f"{log}: no laser scan with a {pose.value} pose")
    return grid, np.asarray(poses, dtype=np.float64)


class _NullContext:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


def register(app: typer.Typer) -> None:
    """Add ``slam map`` to ``app``."""

    @app.command("map")
    @friendly_errors
    def map_command(
        log: Path = typer.Argument(..., help="CARMEN log (.log, .clf, optionally .gz)."),
        out: Path = typer.Option(
            Path("map.yaml"), "--out", "-o", help="Map YAML; the .pgm and .png go beside it."
        ),
        resolution: float = typer.Option(0.05, help="Cell side (m)."),
        pose: PoseSource = typer.Option(
            PoseSource.logged,
            help="logged: the pose stored with each scan (FLASER x y theta); odom: its odometry.",
        ),
        max_clear_range: float | None = typer.Option(
            None, help="Clear no-return beams up to this distance (m); default: do not clear."
        ),
        usable_range: float | None = typer.Option(
            None, help="Ignore obstacles farther than this (m); such beams clear up to it."
        ),
        png: Path | None = typer.Option(
            None, help="Where to write the PNG picture; default: beside the YAML."
        ),
        trajectory: bool = typer.Option(False, help="Draw the scan poses on the PNG."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
    ) -> None:
        """Build a map from the poses in a log; write YAML + PGM (ROS map) and a PNG."""
        if not log.is_file():
            fail(f"{log}: no such file")
        if not resolution > 0.0:
            fail(f"--resolution must be > 0, got {resolution}")
        for name, value in (
            ("--max-clear-range", max_clear_range),
            ("--usable-range", usable_range),
        ):
            if value is not None and not value > 0.0:
                fail(f"{name} must be > 0, got {value}")
        if out.suffix.lower() not in (".yaml", ".yml"):
            fail(f"--out must name a .yaml file, got {out}")
        if png is not None and png.suffix.lower() != ".png":
            fail(f"--png must name a .png file, got {png}")
        started = time.perf_counter()
        grid, poses = build_map(
            log, resolution, pose, max_clear_range, usable_range, progress=not quiet
        )
        grid = grid.cropped(margin=10)
        yaml_path, image_path = save_ros_map(grid, out)
        png_path = save_png(
            grid, png or out.with_suffix(".png"), trajectory=poses if trajectory else None
        )
        elapsed = time.perf_counter() - started
        console.print(
            f"{len(poses)} scans -> {grid.width} x {grid.height} cells at {grid.resolution} m "
            f"({grid.width * grid.resolution:.1f} x {grid.height * grid.resolution:.1f} m) "
            f"in {elapsed:.1f} s",
            highlight=False,
        )
        console.print(f"wrote {yaml_path}, {image_path}, {png_path}", highlight=False)
