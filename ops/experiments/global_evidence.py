"""Global localization's failures: does the truth or the chosen look-alike have more evidence?

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/global_evidence.py \\
        [--kinds office hospital_wing ring] [--world-seed 0] [--starts 10] [--seed 1] \\
        [--config '{"max_beams": 60}']

The starts are those of ``ops/bench/localization.py --cases global`` (the same random points
for the same ``--seed`` and world seed). For each start the localizer runs without an initial
pose for 6 m of travel; at every filter update the scan's end points are kept. For a start
that fails (not within 0.2 m / 5 degrees at 6 m), the look-alike's trajectory is the true one
moved rigidly so that it ends at the final estimate (the hypothesis the filter chose, with the
same motion), and both trajectories are scored by the localizer's own likelihood field (its
``max_beams``, raw log-likelihoods and divided by ``likelihood_gain`` as the weights are).

Prints one row per start: success, final error, and the summed log-likelihood of the truth
less that of the look-alike, over the first 2 m, 5 m and the whole drive. A positive
difference means the truth had more evidence: the filter gave it up too early. About 0 means
the two places are indistinguishable over that travel (a truly ambiguous start).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from localization import SUCCESS_DEG, SUCCESS_M, WINDOW_M, _heading_error, _route_from  # noqa: E402

from slamcore.engine.build import build_localizer  # noqa: E402
from slamcore.engine.intake import subsample  # noqa: E402
from slamcore.engine.localization import LocalizationConfig  # noqa: E402
from slamcore.engine.protocol import feed  # noqa: E402
from slamcore.geometry import between, compose  # noqa: E402
from slamcore.sim import LIDAR_PRESETS, Simulator, TravelMeter, make_world  # noqa: E402


def run_start(base, grid, world, sim_seed: int, loc_seed: int, config) -> dict:
    """Drive one start; the per-update truth, estimate, travel and base-frame end points."""
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=sim_seed)
    localizer = build_localizer(grid, config, sim.laser_spec, loc_seed)
    kept: list = []
    original = localizer._filter_update

    def spy(odom, points, range_max, diagnostics):
        kept.append((points.copy(), range_max))
        original(odom, points, range_max, diagnostics)

    localizer._filter_update = spy
    updates, travel, first_s = [], TravelMeter(), math.nan
    for event in sim.stream():
        n_before = len(kept)
        tick = time.perf_counter()
        estimate = feed(localizer, event.message)
        if n_before == 0 and kept:
            first_s = time.perf_counter() - tick
        if event.kind != "scan":
            continue
        truth = event.true_pose
        driven = travel.add(truth)
        if len(kept) > n_before:
            points, range_max = kept[-1]
            updates.append((driven, truth.as_array(), estimate, points, range_max))
        if driven >= WINDOW_M[1]:
            break
    return {"localizer": localizer, "updates": updates, "first_s": first_s}


def evidence(localizer, updates, end_estimate: np.ndarray) -> dict:
    """Cumulative log-likelihood of the truth less the rigidly moved look-alike trajectory."""
    cfg = localizer.config
    last_truth = updates[-1][1]
    diffs = []
    for driven, truth, _, points, range_max in updates:
        # the look-alike pose: the same motion from the look-alike's end, backwards
        lookalike = compose(end_estimate, between(last_truth, truth))
        beams = subsample(points, cfg.max_beams)
        ll = localizer.log_likelihood(np.vstack((truth, lookalike)), beams, range_max)
        diffs.append((driven, ll[0] - ll[1]))
    diffs = np.array(diffs)
    out = {}
    for limit in (2.0, 5.0, math.inf):
        sel = diffs[diffs[:, 0] <= limit, 1]
        out[limit] = float(sel.sum())
    out["gain"] = cfg.likelihood_gain
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", nargs="+", default=["office", "hospital_wing", "ring"])
    parser.add_argument("--world-seed", type=int, default=0)
    parser.add_argument("--starts", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--config", default="{}")
    args = parser.parse_args()
    config = LocalizationConfig(**json.loads(args.config))
    print("| world | start | success | final error m / deg | dL 2 m | dL 5 m | dL all "
          "| dL all / gain | updates | first update s |")  # fmt: skip
    print("| --- " * 10 + "|")
    for kind in args.kinds:
        base = make_world(f"gen:{kind}:{args.world_seed}", seed=0)
        grid = base.to_occupancy_grid()
        rng = np.random.default_rng([args.seed, args.world_seed])
        successes = 0
        for trial in range(args.starts):
            world = _route_from(base, rng, WINDOW_M[1] + 1.0)
            run = run_start(base, grid, world, args.seed * 1000 + trial, args.seed + trial, config)
            updates = run["updates"]
            last = updates[-1]
            est = np.array([last[2].x, last[2].y, last[2].theta])
            error = math.hypot(est[0] - last[1][0], est[1] - last[1][1])
            herr = abs(_heading_error(est[2], last[1][2]))
            ok = error <= SUCCESS_M and herr <= math.radians(SUCCESS_DEG)
            successes += ok
            if ok:
                print(f"| {kind} | {trial} | yes | {error:.2f} / {math.degrees(herr):.1f} "
                      f"| | | | | {len(updates)} | {run['first_s']:.2f} |", flush=True)  # fmt: skip
                continue
            ev = evidence(run["localizer"], updates, est)
            print(f"| {kind} | {trial} | no | {error:.2f} / {math.degrees(herr):.1f} "
                  f"| {ev[2.0]:.1f} | {ev[5.0]:.1f} | {ev[math.inf]:.1f} "
                  f"| {ev[math.inf] / ev['gain']:.1f} | {len(updates)} "
                  f"| {run['first_s']:.2f} |", flush=True)  # fmt: skip
        print(f"| {kind} | all | {successes}/{args.starts} | | | | | | | |", flush=True)


if __name__ == "__main__":
    main()
