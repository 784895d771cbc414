"""Where a scan match goes when the scan says nothing: the along-track drift in a corridor.

Usage::

    .venv/bin/python ops/experiments/match_drift.py [--world corridor] [--seeds 0 1 2]
        [--methods baseline odom_prior hessian_prior] [--updates 80]

For each method (``ops/experiments/ablation.py`` names) the simulator drives the world's route
with the TiM781 preset and 30 particles. At every filter update the scan-match modes of all
particles are compared with their odometry predictions (the match's start), in the frame of the
prediction: the mean along-track component is how far the matcher moved the robot forward (+) or
back (-) of where odometry put it. Over the first ``--updates`` updates (the first leg of the
corridor, 45 m of featureless walls) that sum is compared with the odometry's own along-track
error over the same stretch (truth minus odometry, projected on the heading), which is what a
perfect matcher would add. A matcher that only corrects odometry error adds about that; a biased
one adds more. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from ablation import make_method_engine

from slamcore.engine.protocol import feed
from slamcore.geometry import between
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world


def run(world_name: str, method: str, seed: int, updates: int) -> dict:
    world = make_world(world_name, seed=seed)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=seed)
    # record_matches=True (make_method_engine): even the baseline keeps every scan match
    engine = make_method_engine(method, 30, sim.laser_spec, seed)
    monitor = engine.degradation_monitor
    corrections: list[float] = []
    odometry: list[np.ndarray] = []
    truth: list[np.ndarray] = []
    last_odom = None
    step = engine.step
    for event in sim.stream():
        feed(engine, event.message)
        if event.kind == "odom":
            last_odom = event.message.pose.as_array()
        elif event.kind == "scan":
            if engine.step == step:
                continue
            step = engine.step
            odometry.append(last_odom)
            truth.append(event.true_pose.as_array())
            if monitor.batch is not None and engine.step >= 1:
                moved = between(monitor.starts, np.asarray(monitor.batch.poses))
                corrections.append(float(np.mean(moved[:, 0])))
            if len(corrections) >= updates:
                break
    odometry_arr, truth_arr = np.array(odometry), np.array(truth)
    # odometry's along-track error over the stretch: sum of per-step (true - odometry) lengths
    true_steps = np.hypot(*np.diff(truth_arr[:, :2], axis=0).T)
    odom_steps = np.hypot(*np.diff(odometry_arr[:, :2], axis=0).T)
    return {
        "method": method,
        "seed": seed,
        "updates": len(corrections),
        "match_along_m": float(np.sum(corrections)),
        "odometry_short_m": float(np.sum(true_steps - odom_steps)),
        "travel_m": float(np.sum(true_steps)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="corridor")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--methods", nargs="+", default=["baseline", "odom_prior", "hessian_prior"])
    parser.add_argument("--updates", type=int, default=80)
    args = parser.parse_args()
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, world {args.world}")
    print(
        "| method | seed | updates | travel [m] | match moved along track [m] "
        "| odometry short by [m] | match bias [% of travel] |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for method in args.methods:
        for seed in args.seeds:
            r = run(args.world, method, seed, args.updates)
            bias = 100.0 * (r["match_along_m"] - r["odometry_short_m"]) / r["travel_m"]
            print(
                f"| {method} | {seed} | {r['updates']} | {r['travel_m']:.1f} "
                f"| {r['match_along_m']:+.3f} | {r['odometry_short_m']:+.3f} | {bias:+.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
