"""Route planning: p99 time across a 100 m x 100 m floor at 5 cm, and reachability in the ward.

Usage: ``NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/planning.py
[--routes 100] [--pairs 200] [--seed 0]``

1. A synthetic 100 m x 100 m floor (2000 x 2000 cells at 5 cm): a grid of 5 m rooms whose
   0.15 m walls each have a 1.2 m door at a random place, so every route winds through doors.
   Routes go from a random free point in the western tenth to one in the eastern tenth, and
   the time of ``Planner.plan`` (A* plus thinning) is taken per route (issue 13: p99 <= 50 ms),
   as wall time and as the thread's CPU time (which other processes on a shared box do not
   inflate), with the load average beside it.
   Building the costmap (distance transform and inflation, once per map) is timed apart.
2. The ``hospital`` world: random pairs of its named places (``hospital_places``); every pair
   must be planned (100 % reachable) with a clearance of at least the robot's radius.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from slamcore.planning import Costmap, CostmapOptions, Planner
from slamcore.sim import hospital_places, make_world

FLOOR_M = 100.0
CELL_M = 0.05
ROOM_M = 5.0
WALL_M = 0.15
DOOR_M = 1.2


def synthetic_floor(seed: int) -> np.ndarray:
    """ROS values (int8 (H, W)): 100 walls, 0 floor; rooms of ``ROOM_M`` with one door a wall."""
    rng = np.random.default_rng(seed)
    n = int(round(FLOOR_M / CELL_M))
    data = np.zeros((n, n), dtype=np.int8)
    wall, room, door = (int(round(v / CELL_M)) for v in (WALL_M, ROOM_M, DOOR_M))
    for k in range(0, n + 1, room):
        lo, hi = max(0, k - wall // 2), min(n, k + wall - wall // 2)
        data[lo:hi, :] = 100
        data[:, lo:hi] = 100
    for i in range(0, n, room):  # a door in every wall segment between two rooms
        for j in range(0, n, room):
            for horizontal in (True, False):
                if (i == 0 and horizontal) or (j == 0 and not horizontal):
                    continue
                offset = int(rng.integers(wall + 2, room - door - wall - 2))
                if horizontal:
                    data[max(0, i - wall) : i + wall, j + offset : j + offset + door] = 0
                else:
                    data[i + offset : i + offset + door, max(0, j - wall) : j + wall] = 0
    return data


def bench_floor(routes: int, seed: int) -> dict:
    data = synthetic_floor(seed)
    started = time.perf_counter()
    costmap = Costmap(data, CELL_M, (0.0, 0.0))
    build_s = time.perf_counter() - started
    planner = Planner(costmap)
    rng = np.random.default_rng(seed + 1)
    free = np.argwhere(costmap.passable())
    west = free[free[:, 1] < costmap.width // 10]
    east = free[free[:, 1] > costmap.width * 9 // 10]

    def point(cells):
        return tuple(costmap.centre(cells[rng.integers(len(cells))])[0])

    planner.plan(point(west), point(east))  # compile / load the kernels
    times, cpu_times, lengths, expanded = [], [], [], []
    for _ in range(routes):
        start, goal = point(west), point(east)
        started, cpu_started = time.perf_counter(), time.thread_time()
        route = planner.plan(start, goal)
        times.append(time.perf_counter() - started)
        cpu_times.append(time.thread_time() - cpu_started)
        lengths.append(route.length_m)
        expanded.append(route.cells_expanded)
    ms = np.array(times) * 1e3
    cpu_ms = np.array(cpu_times) * 1e3
    return {
        "cells": f"{costmap.height} x {costmap.width}",
        "costmap_build_s": round(build_s, 2),
        "routes": routes,
        "p50_ms": round(float(np.percentile(ms, 50)), 1),
        "p99_ms": round(float(np.percentile(ms, 99)), 1),
        "max_ms": round(float(ms.max()), 1),
        "cpu_p99_ms": round(float(np.percentile(cpu_ms, 99)), 1),
        "load_average": round(os.getloadavg()[0], 2),
        "mean_length_m": round(float(np.mean(lengths)), 1),
        "mean_cells_expanded": int(np.mean(expanded)),
    }


def bench_hospital(pairs: int, seed: int) -> dict:
    world = make_world("hospital", seed=seed)
    options = CostmapOptions()
    costmap = Costmap(world.to_ros(), world.resolution, world.origin, options)
    planner = Planner(costmap)
    places = hospital_places()
    rng = np.random.default_rng(seed)
    reached, clearances, failures = 0, [], []
    for _ in range(pairs):
        a, b = rng.choice(len(places), size=2, replace=False)
        start, goal = places[a], places[b]
        try:
            route = planner.plan((start["x"], start["y"]), (goal["x"], goal["y"]))
        except ValueError as exc:
            failures.append(str(exc))
            continue
        reached += 1
        clearances.append(route.min_clearance_m)
    return {
        "places": len(places),
        "pairs": pairs,
        "reachable_percent": round(100.0 * reached / pairs, 1),
        "min_clearance_m": round(float(min(clearances)), 3) if clearances else None,
        "robot_radius_m": options.robot_radius,
        "failures": failures[:3],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--routes", type=int, default=100)
    parser.add_argument("--pairs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, {platform.python_version()}")
    print("floor 100 m x 100 m at 5 cm:", bench_floor(args.routes, args.seed))
    print("hospital places:", bench_hospital(args.pairs, args.seed))


if __name__ == "__main__":
    main()
