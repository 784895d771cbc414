"""Benchmark scan insertion into the occupancy grid, and map consistency on the real logs.

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/grid_insert.py [--repeat 200]

Part 1 times ``OccupancyGrid.insert_scan`` (numba kernel plus the Python wrapper) for three lasers
in a 20 m x 20 m room of random wall distances. Part 2 builds a map from each real log's stored
poses and reports how many of the scans' own end points fall on an occupied cell of the final map
(with GMapping's corrected poses and with raw odometry where the log has it): a sharp, consistent
map puts most of them on walls, a smeared one does not.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slamcore.cli.map_cmds import PoseSource, build_map, read_laser_records
from slamcore.datasets import dataset_file
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserScan, Pose2D

LASERS = {
    "SICK LMS 180 x 1 deg, 80 m": (180, -math.pi / 2, math.pi / 180, 81.83),
    "RPLidar A1 360 x 1 deg, 12 m": (360, -math.pi, math.pi / 180, 12.0),
    "SICK TiM781 811 x 0.33 deg, 25 m": (811, -math.radians(135), math.radians(1 / 3), 25.0),
}
LOGS = {
    "intel-910-rawodom.clf": ("intel/intel-910-rawodom.clf", True),
    "fr079-corrected.log": ("fr079/fr079-corrected.log", False),
    "aces-corrected.log": ("aces/aces-corrected.log", False),
    "csail-corrected.log": ("mit-csail/csail-corrected.log", False),
    "csail-406-rawodom.clf": ("mit-csail/csail-406-rawodom.clf", True),
}


def time_insertion(repeat: int) -> None:
    rng = np.random.default_rng(0)
    header = f"{'laser':36s} {'beams':>5s} {'wall us/scan':>12s} {'cpu us/scan':>11s}"
    print(f"{header} {'cells/scan':>10s}")
    for name, (beams, angle_min, increment, range_max) in LASERS.items():
        ranges = rng.uniform(1.0, min(range_max, 10.0) - 0.1, (repeat, beams))
        ranges[rng.random(ranges.shape) < 0.05] = np.inf
        scans = [LaserScan.create(0.0, r, angle_min, increment, 0.0, range_max) for r in ranges]
        grid = OccupancyGrid(0.05, 400, 400, (-10.0, -10.0))
        grid.insert_scan(Pose2D(), scans[0], max_clear_range=5.0)  # compile / load the cache
        cells = 0
        started, cpu_started = time.perf_counter(), time.process_time()
        for k, scan in enumerate(scans):
            pose = Pose2D(rng.uniform(-2, 2), rng.uniform(-2, 2), 0.01 * k)
            cells += grid.insert_scan(pose, scan, max_clear_range=5.0)
        elapsed, cpu = time.perf_counter() - started, time.process_time() - cpu_started
        print(
            f"{name:36s} {beams:5d} {1e6 * elapsed / repeat:12.0f} {1e6 * cpu / repeat:11.0f} "
            f"{cells / repeat:10.0f}"
        )


def endpoint_agreement(path, pose: PoseSource) -> tuple[float, float, int, float]:
    started = time.perf_counter()
    grid, poses = build_map(path, pose=pose, progress=False)
    elapsed = time.perf_counter() - started
    occupied = grid.occupied(0.65)
    total = on_wall = 0
    for laser_pose, scan, _ in read_laser_records(path, pose):
        valid = scan.valid_mask()
        angles = scan.angles()[valid] + laser_pose.theta
        ranges = scan.ranges[valid]
        col, row = grid.world_to_cell(
            laser_pose.x + ranges * np.cos(angles), laser_pose.y + ranges * np.sin(angles)
        )
        total += col.size
        on_wall += int(np.count_nonzero(occupied[row, col]))
    return on_wall / max(total, 1), elapsed, len(poses), int(occupied.sum())


def map_consistency() -> None:
    header = f"{'log':24s} {'poses':7s} {'scans':>5s} {'build s':>8s} {'on wall':>8s}"
    print(f"\n{header} {'occ cells':>9s}")
    for name, (relative, has_raw_odometry) in LOGS.items():
        path = dataset_file(relative)
        if path is None:
            print(f"{name:24s} (not found)")
            continue
        sources = [PoseSource.logged] + ([PoseSource.odom] if has_raw_odometry else [])
        for source in sources:
            share, elapsed, scans, occupied = endpoint_agreement(path, source)
            print(
                f"{name:24s} {source.value:7s} {scans:5d} {elapsed:8.2f} {share:8.3f} {occupied:9d}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200, help="scans per laser (default 200)")
    parser.add_argument("--skip-logs", action="store_true", help="only time the insertion")
    args = parser.parse_args()
    time_insertion(args.repeat)
    if not args.skip_logs:
        map_consistency()


if __name__ == "__main__":
    main()
