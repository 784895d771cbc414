"""One global start of ``ops/bench/localization.py --cases global``, update by update.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/global_trace.py \\
        --world gen:ring:20 --trial 4 [--seed 1] [--config '{...}']

The start is the bench's (the same random route point, simulator and localizer seeds for the
same ``--seed`` and world). At every filter update it prints the travel (m), the position
error (m) and heading error (deg) of the reported pose, the particles' position spread (m),
``positionInitialized``, whether the distance-field fit was accepted, the particle count and
the localization score, until 6 m of travel.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from localization import WINDOW_M, _heading_error, _route_from  # noqa: E402

from slamcore.engine.build import build_localizer  # noqa: E402
from slamcore.engine.localization import LocalizationConfig  # noqa: E402
from slamcore.engine.protocol import feed  # noqa: E402
from slamcore.sim import LIDAR_PRESETS, Simulator, TravelMeter, make_world  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="gen:ring:20")
    parser.add_argument("--trial", type=int, default=0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--config", default="{}")
    args = parser.parse_args()
    base = make_world(args.world, seed=0)
    grid = base.to_occupancy_grid()
    world_seed = int(args.world.rsplit(":", 1)[1])
    rng = np.random.default_rng([args.seed, world_seed])
    for _ in range(args.trial + 1):  # the bench draws the starts in this order
        world = _route_from(base, rng, WINDOW_M[1] + 1.0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=args.seed * 1000 + args.trial)
    config = LocalizationConfig(**json.loads(args.config))
    localizer = build_localizer(grid, config, sim.laser_spec, args.seed + args.trial)
    print("| travel m | error m | heading error deg | spread m | initialized | fit "
          "| particles | score |")  # fmt: skip
    print("| --- " * 8 + "|")
    travel = TravelMeter()
    for event in sim.stream():
        estimate = feed(localizer, event.message)
        if event.kind != "scan":
            continue
        truth = event.true_pose
        driven = travel.add(truth)
        if estimate.updated:
            d = estimate.diagnostics
            error = math.hypot(estimate.x - truth.x, estimate.y - truth.y)
            heading = math.degrees(_heading_error(estimate.theta, truth.theta))
            print(f"| {driven:.2f} | {error:.3f} | {heading:.1f} | {localizer._spread:.2f} "
                  f"| {d['position_initialized']} | {d.get('refined', '')} "
                  f"| {d['n_particles']} | {d['localization_score']:.2f} |")  # fmt: skip
        if driven >= WINDOW_M[1]:
            break


if __name__ == "__main__":
    main()
