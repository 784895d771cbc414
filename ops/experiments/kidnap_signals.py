"""Which per-update signal tells a kidnapping from a ward full of unmapped objects?

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/kidnap_signals.py \\
        [--seed 1] [--scans 1500] [--kidnaps 10] [--world hospital] [--config '{...}']

Three runs of the localizer's diagnostics at every filter update:

- ``tracking``: the hospital route from the true start, ``--scans`` scans;
- ``clutter``: the same in the world with 120 unmapped objects (the map without them);
- ``kidnap``: ``--kidnaps`` trials of ``ops/bench/localization.py``'s kidnapping on
  ``--world``, the first 10 filter updates after the particle cloud was moved.

For each signal (``agreement``: fraction of the beams ending within 0.15 m of a wall at the
predicted pose; ``through_wall``: fraction whose ray crosses a mapped wall more than the
short-reading margin before its end, at the updated pose (initialized filter only);
``beam_likelihood``: the particles' mean per-beam geometric-mean likelihood of the kept
beams; ``short_beams``: beams of the update's ``max_beams`` left out as short readings) it
prints the 1st, 5th, 50th, 95th and 99th percentiles per run.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from localization import KIDNAP_AFTER_M, _route_from, _teleport_cloud  # noqa: E402

from slamcore.engine.build import build_localizer  # noqa: E402
from slamcore.engine.localization import LocalizationConfig  # noqa: E402
from slamcore.engine.protocol import feed  # noqa: E402
from slamcore.sim import LIDAR_PRESETS, Simulator, TravelMeter, add_clutter, make_world  # noqa: E402
from slamcore.types import Pose2D  # noqa: E402

SIGNALS = ("agreement", "through_wall", "beam_likelihood", "short_beams")


def _collect(localizer, sim, keep, until_scans=None, until_m=None, on_scan=None) -> None:
    travel, scans = TravelMeter(), 0
    for event in sim.stream():
        estimate = feed(localizer, event.message)
        if event.kind != "scan":
            continue
        scans += 1
        truth = event.true_pose
        driven = travel.add(truth)
        if on_scan is not None:
            on_scan(driven, event)
        if estimate.updated and "agreement" in estimate.diagnostics:
            keep(estimate.diagnostics)
        if (until_scans and scans >= until_scans) or (until_m and driven >= until_m):
            return


def tracking(seed: int, scans: int, clutter: bool, config) -> list[dict]:
    world = make_world("hospital", seed=0)
    sim_world = add_clutter(world, 120, seed) if clutter else world
    sim = Simulator(sim_world, lidar=LIDAR_PRESETS["tim781"], seed=seed)
    localizer = build_localizer(world.to_occupancy_grid(), config, sim.laser_spec, seed,
                                initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
    rows: list[dict] = []
    _collect(localizer, sim, rows.append, until_scans=scans)
    return rows[5:]  # the first updates settle the initial cloud


def kidnapped(world_name: str, trials: int, seed: int, config) -> list[dict]:
    base = make_world(world_name, seed=0)
    grid = base.to_occupancy_grid()
    rng = np.random.default_rng([seed, 0x1D])
    rows: list[dict] = []
    for trial in range(trials):
        world = _route_from(base, rng, KIDNAP_AFTER_M + 7.0)
        sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=seed * 1000 + trial)
        localizer = build_localizer(grid, config, sim.laser_spec, seed + trial,
                                    initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
        state = {"at": False, "after": []}

        def on_scan(driven, event, state=state, localizer=localizer):
            if not state["at"] and driven >= KIDNAP_AFTER_M:
                _teleport_cloud(localizer, event.true_pose, rng)
                state["at"] = True

        def keep(diag, state=state):
            if state["at"] and len(state["after"]) < 10:
                state["after"].append(diag)

        _collect(localizer, sim, keep, until_m=KIDNAP_AFTER_M + 3.0, on_scan=on_scan)
        rows += [dict(d) for d in state["after"]]
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--scans", type=int, default=1500)
    parser.add_argument("--kidnaps", type=int, default=10)
    parser.add_argument("--world", default="hospital")
    parser.add_argument("--config", default="{}")
    args = parser.parse_args()
    # recovery off, so that the signals after a kidnapping are those of the wrong belief
    off = {"relocalize_after": 0, "relocalize_through_wall_after": 0,
           "recovery_alpha_slow": 0.0, "recovery_alpha_fast": 0.0}  # fmt: skip
    config = LocalizationConfig(**(off | json.loads(args.config)))
    runs = {
        "tracking": tracking(args.seed, args.scans, False, config),
        "clutter": tracking(args.seed, args.scans, True, config),
        "kidnap": kidnapped(args.world, args.kidnaps, args.seed, config),
    }
    print("| run | updates | signal | p1 | p5 | p50 | p95 | p99 |")
    print("| --- " * 8 + "|")
    for name, rows in runs.items():
        for signal in SIGNALS:
            values = np.array([r.get(signal, np.nan) for r in rows], dtype=np.float64)
            values = values[np.isfinite(values)]
            p = np.percentile(values, [1, 5, 50, 95, 99])
            print(f"| {name} | {values.size} | {signal} | "
                  + " | ".join(f"{v:.3f}" for v in p) + " |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
