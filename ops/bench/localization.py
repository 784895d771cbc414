"""Monte Carlo localization on the true map of a simulated world: accuracy and time per scan.

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/localization.py \
        [--world hospital] [--seeds 1] [--max-scans N] [--cases tracking tracking_no_slip global]

The simulator drives the world's whole route (calibrated-robot odometry error, tim781 LiDAR);
the localizer gets odometry, IMU and scans as a robot would send them, on the world's true map
(``World.to_occupancy_grid()``). Cases:

- ``tracking``: default :class:`LocalizationConfig`, initial pose 0.3 m and 10 degrees off;
- ``tracking_no_slip``: the same with the front-end's ICP slip check off (its cost is most of
  the per-scan time between filter updates);
- ``global``: no initial pose, ``global_particles`` spread over the free cells.

Reported per case: the distance driven until the position error stays below 0.3 m for good,
the position error (RMSE, max) and heading RMSE from 2 m after that to the end, and the time of
``add_scan`` over all scans and over filter updates only (p50, p99). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from slamcore.engine.build import build_localizer
from slamcore.engine.localization import LocalizationConfig
from slamcore.engine.protocol import feed
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.types import Pose2D

CONVERGED_M = 0.3
"""A position error below this, for good, counts as converged."""
SETTLE_M = 2.0
"""Errors are scored from this many metres of driving after convergence."""


def run_case(world_name: str, case: str, seed: int, max_scans: int | None) -> dict:
    world = make_world(world_name, seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=seed)
    config = LocalizationConfig()
    if case == "tracking_no_slip":
        config = LocalizationConfig(fusion={"slip": {"enabled": False}})
    initial = None
    if case != "global":
        x, y, theta = world.start_pose()
        initial = Pose2D(x + 0.3 * math.cos(1.0), y + 0.3 * math.sin(1.0), theta + 0.1745)
    started = time.perf_counter()
    localizer = build_localizer(
        world.to_occupancy_grid(), config, sim.laser_spec, seed, initial_pose=initial
    )
    setup_s = time.perf_counter() - started
    rows, times, update_times = [], [], []
    distance, previous = 0.0, None
    for event in sim.stream():
        tick = time.perf_counter()
        estimate = feed(localizer, event.message)
        elapsed = time.perf_counter() - tick
        if event.kind == "scan":
            times.append(elapsed)
            if estimate.updated:
                update_times.append(elapsed)
            truth = event.true_pose
            if previous is not None:
                distance += math.hypot(truth.x - previous.x, truth.y - previous.y)
            previous = truth
            heading = (estimate.theta - truth.theta + math.pi) % (2 * math.pi) - math.pi
            rows.append((distance, math.hypot(estimate.x - truth.x, estimate.y - truth.y), heading))
            if max_scans is not None and len(rows) >= max_scans:
                break
    return _summary(np.array(rows), np.array(times), np.array(update_times), setup_s) | {
        "case": case,
        "particles": config.global_particles if case == "global" else config.particles,
        "seed": seed,
    }


def _summary(rows: np.ndarray, times: np.ndarray, update_times: np.ndarray, setup_s: float):
    lost = np.flatnonzero(rows[:, 1] >= CONVERGED_M)
    if lost.size == 0:
        converged_m = 0.0
    elif lost[-1] + 1 < rows.shape[0]:
        converged_m = float(rows[lost[-1] + 1, 0])
    else:
        converged_m = math.inf
    scored = rows[rows[:, 0] >= converged_m + SETTLE_M]
    out = {
        "scans": int(rows.shape[0]),
        "driven_m": float(rows[-1, 0]),
        "converged_after_m": converged_m,
        "rmse_m": math.nan,
        "max_m": math.nan,
        "heading_rmse_deg": math.nan,
        "scan_p50_ms": float(np.percentile(times, 50) * 1e3),
        "scan_p99_ms": float(np.percentile(times, 99) * 1e3),
        "update_p50_ms": float(np.percentile(update_times, 50) * 1e3),
        "update_p99_ms": float(np.percentile(update_times, 99) * 1e3),
        "updates": int(update_times.size),
        "setup_s": setup_s,
    }
    if scored.size:
        out["rmse_m"] = float(np.sqrt(np.mean(scored[:, 1] ** 2)))
        out["max_m"] = float(scored[:, 1].max())
        out["heading_rmse_deg"] = float(np.degrees(np.sqrt(np.mean(scored[:, 2] ** 2))))
    return out


def markdown(world: str, results: list[dict]) -> str:
    lines = [
        f"Monte Carlo localization on the true `{world}` map (tim781, calibrated odometry)",
        "",
        "| case | seed | particles | scans | driven m | converged after m | RMSE m | max m "
        "| heading RMSE deg | scan p50 ms | scan p99 ms | update p50 ms | update p99 ms |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in results:
        lines.append(
            f"| {r['case']} | {r['seed']} | {r['particles']} | {r['scans']} | {r['driven_m']:.0f} "
            f"| {r['converged_after_m']:.1f} | {r['rmse_m']:.3f} | {r['max_m']:.3f} "
            f"| {r['heading_rmse_deg']:.2f} | {r['scan_p50_ms']:.2f} | {r['scan_p99_ms']:.2f} "
            f"| {r['update_p50_ms']:.2f} | {r['update_p99_ms']:.2f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="hospital")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--max-scans", type=int, default=None)
    parser.add_argument(
        "--cases", nargs="+", default=["tracking", "tracking_no_slip", "global"],
        choices=["tracking", "tracking_no_slip", "global"],
    )  # fmt: skip
    args = parser.parse_args()
    results = [
        run_case(args.world, case, seed, args.max_scans)
        for case in args.cases
        for seed in args.seeds
    ]
    print(markdown(args.world, results))


if __name__ == "__main__":
    main()
