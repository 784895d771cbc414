"""A ROS 2 bag against its CARMEN twin: read and replay speed (issue 16: within 10 %).

Usage: ``NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/bag_replay.py
[--world hospital] [--duration 600] [--particles 5] [--out DIR] [--no-replay]``

Simulates the drive as a CARMEN log, then writes the records that replay feeds from it
(:func:`slamcore.engine.replay.log_records`: odometry, IMU, scans) into an mcap bag, so that both
files hold the same messages. Times reading every record of each, then, unless ``--no-replay``,
a full replay of each with the same seed (after a warm-up that loads the numba kernels).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

from slamcore.engine import EngineConfig, build_engine
from slamcore.engine.replay import laser_spec_from_log, log_records, replay_log
from slamcore.io.rosbag_writer import BagWriter
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world


def _write_twin(log: Path, bag: Path) -> None:
    laser = laser_spec_from_log(log)
    with BagWriter(bag) as writer:
        writer.write_laser_mount(laser.mount, 0.0)
        for _, message in log_records(log):
            writer.write_message(message)


def _read_s(path: Path) -> tuple[float, int]:
    started = time.perf_counter()
    count = sum(1 for _ in log_records(path))
    return time.perf_counter() - started, count


def _replay_s(path: Path, particles: int, max_scans: int | None = None) -> tuple[float, int]:
    config = EngineConfig().with_overrides({"filter": {"particles": particles}})
    engine = build_engine(config, laser_spec_from_log(path), seed=0)
    started = time.perf_counter()
    stats = replay_log(engine, path, max_scans=max_scans)
    return time.perf_counter() - started, stats.scans


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="hospital")
    parser.add_argument("--duration", type=float, default=600.0)
    parser.add_argument("--particles", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="keep the files here")
    parser.add_argument("--no-replay", action="store_true", help="time only the reading")
    args = parser.parse_args()

    out = args.out or Path(tempfile.mkdtemp(prefix="bag-bench-"))
    sim = Simulator(make_world(args.world, seed=args.seed), lidar=LIDAR_PRESETS["tim781"],
                    seed=args.seed, repeat=True)  # fmt: skip
    log = sim.write(out, duration_s=args.duration, name="drive")["log"]
    bag = out / "drive.mcap"
    started = time.perf_counter()
    _write_twin(log, bag)
    write_s = time.perf_counter() - started

    load = os.getloadavg()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, load average "
        f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f}"
    )
    print(f"{args.duration:.0f} s drive: {log.stat().st_size / 2**20:.1f} MiB CARMEN, "
          f"{bag.stat().st_size / 2**20:.1f} MiB mcap (written in {write_s:.1f} s)")  # fmt: skip
    for name, path in (("CARMEN", log), ("mcap", bag)):
        seconds, count = _read_s(path)
        print(f"read {name:6s}: {count} records in {seconds:.2f} s ({count / seconds:.0f} /s)")
    if args.no_replay:
        return
    _replay_s(log, args.particles, max_scans=50)  # warm-up: the numba kernels load
    for name, path in (("CARMEN", log), ("mcap", bag)):
        seconds, scans = _replay_s(path, args.particles)
        print(f"replay {name:6s}: {scans} scans in {seconds:.1f} s ({scans / seconds:.1f} scans/s)"
              f", {args.particles} particles")  # fmt: skip


if __name__ == "__main__":
    main()
