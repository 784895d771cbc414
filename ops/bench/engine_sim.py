"""SLAM accuracy in simulated worlds with exact ground truth (issue 3: hospital and loop targets).

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/engine_sim.py \
        [--worlds hospital loop] [--seeds 0 1 2] [--particles 30] [--duration S] [--lidar tim781]
        [--config '{"variants": {"degradation": "mlp", "compensation": "faithful"}}']

For each world and seed: the simulator drives the world's whole route (or ``--duration`` s) with
calibrated-robot odometry error (``OdometryNoise()``: wheel radius 0.5 %, wheel mismatch
0.05 %, track width 1 %, random noise per metre and per radian), a 100 Hz IMU, and the chosen
LiDAR. The engine gets odometry, IMU and scans exactly as a robot would send them. Reported:

- ATE RMSE (m) of the engine's pose at every scan against the true base pose, without alignment
  (the simulator's odometry frame is the world frame at the start, and so is the engine's) and
  SE(2)-aligned (evo's ``-a``), and raw odometry's unaligned ATE;
- the final trajectory's ATE (unaligned): ``engine.trajectory()`` at the end, what
  ``slam replay`` writes, after the last loop-closure correction;
- map error: distance of each occupied cell of the engine's final map (p >= 0.65) to the nearest
  true wall (mean, median, p95, m) and the share of true wall surface covered;
- wall time and scans per second.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.eval.ate import ate
from slamcore.eval.map_error import map_error
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world


def run(
    world_name: str,
    seed: int,
    particles: int,
    duration: float | None,
    lidar: str,
    overrides: dict | None = None,
) -> dict:
    world = make_world(world_name, seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS[lidar], seed=seed)
    config = EngineConfig().with_overrides({"filter": {"particles": particles}})
    if overrides:
        config = config.with_overrides(overrides)
    engine = build_engine(config, sim.laser_spec, seed)
    estimates, truth, odometry = [], [], []
    last_odom = None
    started = time.perf_counter()
    scans = 0
    for event in sim.stream(duration_s=duration):
        estimate = feed(engine, event.message)
        if event.kind == "odom":
            last_odom = event.message
        elif event.kind == "scan":
            scans += 1
            t = event.message.timestamp
            estimates.append([t, estimate.x, estimate.y, estimate.theta])
            pose = event.true_pose
            truth.append([t, pose.x, pose.y, pose.theta])
            if last_odom is not None:
                odometry.append([t, last_odom.x, last_odom.y, last_odom.theta])
    wall = time.perf_counter() - started
    slam = ate(np.array(estimates), np.array(truth), align=False)
    aligned = ate(np.array(estimates), np.array(truth), align=True)
    raw = ate(np.array(odometry), np.array(truth), align=False)
    final = ate(engine.trajectory(), np.array(truth), align=False)
    grid = engine.occupancy_grid()
    occupied = grid.probabilities() >= 0.65
    error = map_error(
        occupied, grid.resolution, tuple(grid.origin), world.occupied, world.resolution,
        tuple(world.origin),
    )  # fmt: skip
    return {
        "world": world_name,
        "seed": seed,
        "scans": scans,
        "wall_s": wall,
        "ate_rmse": slam.rmse,
        "ate_max": slam.max,
        "ate_aligned": aligned.rmse,
        "ate_final": final.rmse,
        "odom_rmse": raw.rmse,
        "map_mean": error.mean,
        "map_median": error.median,
        "map_p95": error.p95,
        "coverage": error.coverage,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", nargs="+", default=["hospital", "loop"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--lidar", default="tim781")
    parser.add_argument(
        "--config", default=None, help="engine config overrides as JSON, e.g. '{\"variants\": ...}'"
    )
    args = parser.parse_args()
    overrides = json.loads(args.config) if args.config else None
    print(
        "| world | seed | scans | wall s | ATE RMSE m | ATE max m | ATE RMSE SE(2)-aligned m | "
        "final trajectory ATE m | odometry RMSE m | "
        "map error mean / median / p95 m | wall coverage |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |")
    for world in args.worlds:
        for seed in args.seeds:
            r = run(world, seed, args.particles, args.duration, args.lidar, overrides)
            print(
                f"| {r['world']} | {r['seed']} | {r['scans']} | {r['wall_s']:.0f} | "
                f"{r['ate_rmse']:.3f} | {r['ate_max']:.3f} | {r['ate_aligned']:.3f} | "
                f"{r['ate_final']:.3f} | "
                f"{r['odom_rmse']:.2f} | "
                f"{r['map_mean']:.3f} / {r['map_median']:.3f} / {r['map_p95']:.3f} | "
                f"{r['coverage']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
