"""Simulator speed: 10 minutes of driving with a 15 Hz SICK TiM781 (issue 2: under 30 s).

Usage: ``NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/sim_speed.py
[--world hospital] [--duration 600] [--lidar tim781] [--write DIR]``

Times ``Simulator.stream`` (all events consumed, nothing written) after a short warm-up that
loads the numba kernels, then, with ``--write``, the same run written as CARMEN + TUM + map.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

from slamcore.sim import LIDAR_PRESETS, Simulator, make_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="hospital")
    parser.add_argument("--duration", type=float, default=600.0)
    parser.add_argument("--lidar", default="tim781")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", type=Path, default=None, help="also time writing the run here")
    args = parser.parse_args()

    started = time.perf_counter()
    world = make_world(args.world, seed=args.seed)
    world_s = time.perf_counter() - started
    lidar = LIDAR_PRESETS[args.lidar]
    list(Simulator(world, lidar=lidar, seed=args.seed).stream(duration_s=1.0))  # warm-up

    sim = Simulator(world, lidar=lidar, seed=args.seed, repeat=True)
    counts: dict[str, int] = {}
    started = time.perf_counter()
    cpu_started = time.process_time()
    for event in sim.stream(duration_s=args.duration):
        counts[event.kind] = counts.get(event.kind, 0) + 1
    wall = time.perf_counter() - started
    cpu = time.process_time() - cpu_started

    load = os.getloadavg()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}"
    )
    print(
        f"world {args.world!r}: {world.width} x {world.height} cells at {world.resolution} m, "
        f"built in {world_s:.2f} s"
    )
    print(
        f"simulated {args.duration:.0f} s with {args.lidar} ({lidar.n_beams} beams, "
        f"{lidar.rate_hz} Hz): {counts}"
    )
    print(
        f"stream: {wall:.2f} s wall, {cpu:.2f} s CPU "
        f"({args.duration / wall:.0f}x real time; limit 30 s)"
    )
    if args.write is not None:
        started = time.perf_counter()
        paths = sim.write(args.write, duration_s=args.duration, name=f"bench_{args.world}")
        size = paths["log"].stat().st_size / 1e6
        print(f"write: {time.perf_counter() - started:.2f} s wall, log {size:.0f} MB")


if __name__ == "__main__":
    main()
