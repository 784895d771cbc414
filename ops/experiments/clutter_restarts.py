"""Why does tracking in a cluttered ward restart global localization? Update by update.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/clutter_restarts.py \\
        [--seed 2] [--scans 6649] [--clutter 120] [--config '{...}']

Drives ``ops/bench/localization.py``'s ``clutter`` case (the hospital, ``--clutter`` unmapped
objects in the simulator's world, not in the map) and records, at every filter update, the
true error, the particles' spread, the fraction of beams through mapped walls at the reported
pose and at the *true* pose (``through_wall`` of the localizer and the same kernel at the
truth), the random poses injected by augmented MCL and any relocalization. It prints one line
per relocalization or injection (with the 5 updates before it) and a summary: how often each
mechanism fired, and the through-wall fraction at the truth (p50 / p95 / p99 / max), which is
what a detector sees when the pose is right.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from localization import _heading_error  # noqa: E402

from slamcore.engine.build import build_localizer  # noqa: E402
from slamcore.engine.localization import LocalizationConfig  # noqa: E402
from slamcore.engine.protocol import feed  # noqa: E402
from slamcore.sim import LIDAR_PRESETS, Simulator, TravelMeter, add_clutter, make_world  # noqa: E402
from slamcore.types import Pose2D  # noqa: E402


def run(seed: int, scans: int, clutter: int, config: LocalizationConfig) -> list[dict]:
    """One drive of the cluttered hospital; a dict per filter update."""
    world = make_world("hospital", seed=0)
    sim = Simulator(add_clutter(world, clutter, seed), lidar=LIDAR_PRESETS["tim781"], seed=seed)
    x, y, theta = world.start_pose()
    initial = Pose2D(x + 0.3 * math.cos(1.0), y + 0.3 * math.sin(1.0), theta + 0.1745)
    localizer = build_localizer(world.to_occupancy_grid(), config, sim.laser_spec, seed,
                                initial_pose=initial)  # fmt: skip
    rows: list[dict] = []
    travel, n = TravelMeter(), 0
    for event in sim.stream():
        estimate = feed(localizer, event.message)
        if event.kind != "scan":
            continue
        n += 1
        truth = event.true_pose
        driven = travel.add(truth)
        d = estimate.diagnostics
        if estimate.updated and "agreement" in d:
            beams = localizer._beams  # the update's kept beams, as the detector sees them
            rows.append({
                "driven": driven,
                "error": math.hypot(estimate.x - truth.x, estimate.y - truth.y),
                "heading_deg": math.degrees(_heading_error(estimate.theta, truth.theta)),
                "spread": localizer._spread,
                "through": float(d.get("through_wall", 0.0)),
                "through_truth": localizer._through_wall_fraction(truth.as_array(), beams),
                "injected": int(d.get("injected", 0)),
                "relocalized": d.get("relocalized", "") or ("local" if d.get("local_fix") else ""),
                "score": float(d["localization_score"]),
                "particles": int(d["n_particles"]),
                "hidden": bool(d.get("map_hidden", False)),
                "short": int(d.get("short_beams", 0)),
            })  # fmt: skip
        if n >= scans:
            break
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--scans", type=int, default=6649)
    parser.add_argument("--clutter", type=int, default=120)
    parser.add_argument("--config", default="{}")
    args = parser.parse_args()
    config = LocalizationConfig(**json.loads(args.config))
    rows = run(args.seed, args.scans, args.clutter, config)
    print("| driven m | error m | heading deg | spread m | through (est) | through (truth) "
          "| injected | relocalized | score | particles |")  # fmt: skip
    print("| --- " * 10 + "|")
    shown = set()
    for i, r in enumerate(rows):
        if r["relocalized"] or r["injected"]:
            for k in range(max(0, i - 5), i + 1):
                if k in shown:
                    continue
                shown.add(k)
                q = rows[k]
                print(f"| {q['driven']:.1f} | {q['error']:.3f} | {q['heading_deg']:.1f} "
                      f"| {q['spread']:.3f} | {q['through']:.3f} | {q['through_truth']:.3f} "
                      f"| {q['injected']} | {q['relocalized']} | {q['score']:.2f} "
                      f"| {q['particles']} |")  # fmt: skip
    errors = np.array([r["error"] for r in rows])
    truth = np.array([r["through_truth"] for r in rows])
    est = np.array([r["through"] for r in rows])
    print(
        f"\nupdates {len(rows)}, relocalizations {sum(bool(r['relocalized']) for r in rows)}, "
        f"updates with injection {sum(r['injected'] > 0 for r in rows)}; "
        f"error RMSE {np.sqrt(np.mean(errors**2)):.3f} m, max {errors.max():.3f} m"
    )
    for name, v in (("truth", truth), ("estimate", est)):
        p = np.percentile(v, [50, 95, 99])
        print(
            f"through-wall at the {name}: p50 {p[0]:.3f}, p95 {p[1]:.3f}, p99 {p[2]:.3f}, "
            f"max {v.max():.3f}; > 0.5 in {np.mean(v > 0.5):.3f} of the updates"
        )
    ok = errors < 0.3
    if ok.any():
        print(
            f"through-wall at the estimate when the error is < 0.3 m: max {est[ok].max():.3f}, "
            f"> 0.5 in {np.mean(est[ok] > 0.5):.3f}"
        )


if __name__ == "__main__":
    main()
