"""Loop closure in a simulated world: closures accepted, why candidates were refused, ATE.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/loop_closure.py \\
        --world loop --seed 1 [--config '{"loop_closure": {"min_initial_overlap": 0.1}}']

The engine runs with ``loop_closure.enabled`` (plus the overrides), 30 particles and the TiM781
over the world's whole route. Printed: ATE (unaligned) of the pose at every scan as it was
reported and of the final trajectory (after the last correction), the loop closer's counters,
and the refusal reasons of the closure search, counted over the run.
"""

from __future__ import annotations

import argparse
import collections
import json
import time

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.eval.ate import ate
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--world", default="loop")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--config", default="{}", help="JSON engine config overrides")
    args = parser.parse_args()
    world = make_world(args.world, seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=args.seed)
    config = EngineConfig().with_overrides(
        {"filter": {"particles": args.particles}, "loop_closure": {"enabled": True}}
    )
    config = config.with_overrides(json.loads(args.config))
    engine = build_engine(config, sim.laser_spec, args.seed)
    estimates, truth = [], []
    refused: collections.Counter[str] = collections.Counter()
    started = time.perf_counter()
    for event in sim.stream():
        estimate = feed(engine, event.message)
        if event.kind != "scan":
            continue
        t = event.message.timestamp
        estimates.append([t, estimate.x, estimate.y, estimate.theta])
        pose = event.true_pose
        truth.append([t, pose.x, pose.y, pose.theta])
        if engine.loop_closing is None:
            continue
        report = engine.loop_closing.closer.last_search
        if estimate.updated and report is not None and report.node == engine.step:
            refused.update(report.rejected.values())
    wall = time.perf_counter() - started
    result = ate(np.array(estimates), np.array(truth), align=False)
    final = ate(engine.trajectory(), np.array(truth), align=False)
    print(
        f"{args.world} seed {args.seed}: ATE online {result.rmse:.3f} m (max {result.max:.3f}), "
        f"final trajectory {final.rmse:.3f} m (max {final.max:.3f}), wall {wall:.1f} s"
    )
    if engine.loop_closing is None:
        return
    print("loop closer:", engine.loop_closing.diagnostics())
    print("candidates refused:", dict(refused.most_common()))


if __name__ == "__main__":
    main()
