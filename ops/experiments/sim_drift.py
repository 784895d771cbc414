"""Odometry drift of the simulator's error presets, and (``--engine``) a SLAM sanity run.

Usage: ``NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/sim_drift.py
[--engine SECONDS]``

For each built-in world and odometry preset it drives the whole route and prints the final and
the largest position error of raw odometry against the truth, and the final heading error.
``--engine S`` also feeds S seconds of the hospital run to the engine (default config) and
prints the ATE (SE(2)-aligned, at scan times) of the engine and of raw odometry.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.protocol import feed
from slamcore.eval.ate import ate
from slamcore.sim import ImuNoise, LidarModel, OdometryNoise, Simulator, make_world


def drift_table() -> None:
    cheap = LidarModel("none", 1, 0.0, 0.01, 0.0, 10.0, 1.0)
    print("| world | odometry | route m | final error m | max error m | final heading deg |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for name in ("hospital", "corridor", "loop", "office"):
        world = make_world(name)
        for label, noise in (
            ("calibrated", OdometryNoise()),
            ("uncalibrated", OdometryNoise.uncalibrated()),
        ):
            sim = Simulator(
                world, lidar=cheap, odometry=noise, odom_rate_hz=10.0, imu=ImuNoise(rate_hz=1.0)
            )
            odom = [e for e in sim.stream() if e.kind == "odom"]
            truth = np.array([e.true_pose.as_array() for e in odom])
            measured = np.array([[e.message.x, e.message.y, e.message.theta] for e in odom])
            error = np.hypot(*(truth[:, :2] - measured[:, :2]).T)
            length = np.hypot(*np.diff(truth[:, :2], axis=0).T).sum()
            heading = (truth[-1, 2] - measured[-1, 2] + math.pi) % (2 * math.pi) - math.pi
            print(
                f"| {name} | {label} | {length:.0f} | {error[-1]:.2f} | {error.max():.2f} | "
                f"{math.degrees(heading):.1f} |"
            )


def engine_run(seconds: float) -> None:
    sim = Simulator(make_world("hospital"), seed=1)
    engine = build_engine(laser=sim.laser_spec, seed=0)
    truth, odometry = [], []
    started = time.perf_counter()
    for event in sim.stream(duration_s=seconds):
        feed(engine, event.message)
        if event.kind == "odom":
            odometry.append(
                (event.timestamp, event.message.x, event.message.y, event.message.theta)
            )
        elif event.kind == "scan":
            pose = event.true_pose
            truth.append((event.timestamp, pose.x, pose.y, pose.theta))
    wall = time.perf_counter() - started
    truth_array = np.array(truth)
    for label, trajectory in (("engine", engine.trajectory()), ("odometry", np.array(odometry))):
        stats = ate(trajectory, truth_array)
        print(
            f"{label}: ATE rmse {stats.translation.rmse:.3f} m, mean "
            f"{stats.translation.mean:.3f} m, max {stats.translation.max:.3f} m, "
            f"rotation rmse {stats.rotation_deg.rmse:.2f} deg ({stats.n_matched} scans)"
        )
    print(f"{seconds:.0f} s of hospital data in {wall:.1f} s wall")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engine", type=float, default=None, metavar="SECONDS")
    args = parser.parse_args()
    drift_table()
    if args.engine:
        engine_run(args.engine)


if __name__ == "__main__":
    main()
