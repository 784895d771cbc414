"""Writing a simulated run: CARMEN log, TUM ground truth, the true map and a metadata file.

Log conventions (also written into the log's header comments):

- ``ODOM`` lines and the ``odom_*`` fields of laser lines are the simulated wheel odometry.
- The ``x y theta`` (FLASER) / ``laser_pose`` (ROBOTLASER1) fields hold the TRUE pose of the
  laser (base pose composed with the mount), as in CARMEN, like the ``*-rawodom.clf`` datasets
  hold a corrected pose there: a SLAM run must use only the odometry fields. The ``odom_*`` /
  ``robot_pose`` fields are the base's odometry pose. The full ground truth (base) is in the TUM
  file.
- 180-beam scans from -90 deg (the ``sick_lms`` preset) are FLASER lines; other geometries are
  ROBOTLASER1 lines, which carry their angles. No-return readings are written as ``range_max``
  (FLASER) or ``nan``/``inf`` (ROBOTLASER1).
- The LiDAR mount is recorded as CARMEN's ``robot_frontlaser_offset``,
  ``robot_frontlaser_side_offset`` and ``robot_frontlaser_angular_offset`` parameters.

With ``bag`` the same run also goes into a ROS bag (:class:`slamcore.io.rosbag_writer.BagWriter`):
``/scan``, ``/odom``, ``/imu``, the laser mount on ``/tf_static``, the true map on ``/map``
(stamped at the start), and the TRUE base pose on ``/ground_truth`` (``PoseStamped``, map frame)
with the ``map`` -> ``odom`` transform it implies on ``/tf``, so that a viewer draws the scans
where they belong.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from slamcore.io.carmen import CarmenWriter, flaser_geometry
from slamcore.io.tum import write_tum
from slamcore.sim.mapfile import write_ros_map
from slamcore.types import LaserScan

if TYPE_CHECKING:
    from slamcore.io.rosbag_writer import BagWriter


def _laser_sensor(scan: LaserScan) -> str:
    angle_min, increment = flaser_geometry(scan.n_beams)
    flaser = math.isclose(scan.angle_min, angle_min, abs_tol=1e-6) and math.isclose(
        scan.angle_increment, increment, abs_tol=1e-9
    )
    return "FLASER" if flaser else "ROBOTLASER1"


def _metadata(sim, name: str, paths: dict[str, Path]) -> dict:
    world = sim.world
    return {
        "world": world.name,
        "description": world.description,
        "seed": sim.seed,
        "start_time": sim.start_time,
        "odom_rate_hz": sim.odom_rate_hz,
        "lidar": {**dataclasses.asdict(sim.lidar), "mount": list(sim.lidar.mount.as_array())},
        "odometry_noise": dataclasses.asdict(sim.odometry),
        "imu_noise": dataclasses.asdict(sim.imu),
        "drive_limits": dataclasses.asdict(sim.limits),
        "slip_events": [dataclasses.asdict(e) for e in sim.slip_events],
        "people": [dataclasses.asdict(p) for p in sim.people],
        "clock_offsets": dict(sim.clock_offsets),
        "world_resolution": world.resolution,
        "world_origin": list(world.origin),
        "route": world.route.tolist(),
        "files": {key: path.name for key, path in paths.items()},
    }


def _open_bag(sim, path: Path) -> BagWriter:
    """A bag for the run, holding the laser mount and the true map already."""
    from slamcore.io.rosbag_writer import BagWriter  # rosbags costs 8 MB of RSS: only for bags

    bag = BagWriter(path)
    bag.write_laser_mount(sim.lidar.mount, sim.start_time)
    world = sim.world
    bag.write_map(sim.start_time, world.to_ros(), world.resolution, world.origin)
    return bag


def write_run(
    sim,
    out_dir: Path,
    duration_s: float | None,
    name: str,
    progress: Callable[[float], None] | None = None,
    bag: Path | None = None,
) -> dict[str, Path]:
    """Simulate once and write ``name.clf``, ``name.tum``, ``name_map.yaml`` (+ ``.pgm``) and
    ``name.json`` (all settings and the slip events) into ``out_dir``.

    ``progress`` is called with the simulated seconds so far, about once per simulated second.
    ``bag`` also writes the run as a ROS bag there (see the module notes).
    Returns ``{"log", "truth", "map", "map_image", "meta"}`` paths (and ``"bag"``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "log": out_dir / f"{name}.clf",
        "truth": out_dir / f"{name}.tum",
        "map": out_dir / f"{name}_map.yaml",
        "map_image": out_dir / f"{name}_map.pgm",
        "meta": out_dir / f"{name}.json",
    }
    lidar = sim.lidar
    header = [
        f"slamcore simulation: world {sim.world.name!r} ({sim.world.description}), seed {sim.seed}",
        f"lidar {lidar.name}: {lidar.n_beams} beams, {lidar.rate_hz} Hz, "
        f"range {lidar.range_min}..{lidar.range_max} m",
        "ODOM and odom_*/robot_pose fields: simulated wheel odometry of the base. FLASER x y theta"
        " / ROBOTLASER1 laser_pose: the TRUE laser pose (use only odometry fields for SLAM).",
        f"ground truth: {paths['truth'].name} (TUM); true map: {paths['map'].name}",
    ]
    if any(sim.clock_offsets.values()):
        offsets = ", ".join(f"{k} {v:+.4f} s" for k, v in sim.clock_offsets.items())
        header.append(f"sensor clock offsets (stamp + offset = true time): {offsets}")
    truth: list[tuple[float, float, float, float]] = []
    next_report = 1.0
    if bag is not None:
        paths["bag"] = bag
    with ExitStack() as files:
        writer = files.enter_context(CarmenWriter(paths["log"], header_comments=header))
        bag_writer = None if bag is None else files.enter_context(_open_bag(sim, bag))
        mount = lidar.mount
        writer.write_param("robot_frontlaser_offset", repr(mount.x), sim.start_time)
        writer.write_param("robot_frontlaser_side_offset", repr(mount.y), sim.start_time)
        writer.write_param("robot_frontlaser_angular_offset", repr(mount.theta), sim.start_time)
        sensor = None
        for event in sim.stream(duration_s):
            message = event.message
            if event.kind == "odom":
                writer.write_odometry(message)
            elif event.kind == "imu":
                writer.write_imu(message)
            else:
                # CARMEN laser lines have no range_min; closer readings are already NaN.
                scan = dataclasses.replace(message, range_min=0.0)
                sensor = sensor or _laser_sensor(scan)
                laser_pose = event.true_pose.compose(mount)
                writer.write_laser(scan, laser_pose, event.odom_pose, sensor=sensor)
            if bag_writer is not None:
                bag_writer.write_message(message)
                if event.kind == "scan":
                    bag_writer.write_pose(message.timestamp, event.true_pose, "/ground_truth")
            if event.kind != "imu" and (not truth or truth[-1][0] != event.true_time):
                pose = event.true_pose
                truth.append((event.true_time, pose.x, pose.y, pose.theta))
            if progress is not None and event.true_time - sim.start_time >= next_report:
                progress(event.true_time - sim.start_time)
                next_report += 1.0
    write_tum(
        paths["truth"],
        np.array(truth).reshape(-1, 4),
        comments=[f"ground truth of {paths['log'].name}: base pose in the world frame"],
    )
    written = write_ros_map(
        sim.world.to_ros(), sim.world.resolution, sim.world.origin, paths["map"]
    )
    paths["map_image"] = Path(written[1])
    paths["meta"].write_text(json.dumps(_metadata(sim, name, paths), indent=2))
    return paths
