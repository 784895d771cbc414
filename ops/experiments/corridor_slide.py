"""How far each particle's scan match moves from its odometry prediction along a corridor.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/corridor_slide.py \\
        [--world hospital_wing:16] [--odometry calibrated] [--window 40 60] \\
        [--config '{}' '{"matcher": {"degenerate_ratio": 0.3}}' ...]

The world is the generated world of ``ops/bench/worlds.py`` (same generator options, simulator
seed 0, TiM781, 30 particles). For every filter update whose scan falls in ``--window``
(seconds of the drive), the proposal's scan matches are compared with their starts (each
particle's odometry prediction): the "slide" along the robot's heading (the corridor's axis on
a straight leg) and across it. Printed per configuration: the slide's mean and spread along
and across, the spread of the heading corrections, and the position error of the reported
pose over the window. A featureless corridor gives the scan nothing to fix along its axis, so
there the slide should stay near zero and the estimate follow the odometry.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.sim.generator import GeneratorOptions, generate_world
from slamcore.sim.scenario import Scenario


class SlideRecorder:
    """A proposal match observer: keeps (start, match) pose pairs of every particle."""

    def __init__(self) -> None:
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []

    def observe(self, starts, batch, n_score_points) -> None:
        self.pairs.append((np.array(starts), np.array(batch.poses)))


def slide_statistics(pairs) -> dict[str, float]:
    """Mean and spread (m, deg) of the matches' moves in each start's heading frame."""
    along, across, turn = [], [], []
    for starts, poses in pairs:
        delta = poses - starts
        c, s = np.cos(starts[:, 2]), np.sin(starts[:, 2])
        along.append(c * delta[:, 0] + s * delta[:, 1])
        across.append(-s * delta[:, 0] + c * delta[:, 1])
        turn.append(np.degrees(np.angle(np.exp(1j * delta[:, 2]))))
    along, across, turn = (np.concatenate(v) for v in (along, across, turn))
    return {
        "along_mean": float(along.mean()),
        "along_sd": float(along.std()),
        "across_sd": float(across.std()),
        "turn_sd_deg": float(turn.std()),
    }


def run(world_name: str, odometry: str, window: tuple[float, float], overrides: dict) -> dict:
    kind, seed = world_name.split(":")
    world = generate_world(kind, int(seed), GeneratorOptions(corridor_m=(20.0, 40.0)))
    sim = Scenario(world.name, 0, odometry, "tim781").simulator(world)
    config = EngineConfig().with_overrides(overrides) if overrides else EngineConfig()
    engine = build_engine(config, sim.laser_spec, 0)
    recorder = SlideRecorder()
    engine.proposal.match_observers = (*engine.proposal.match_observers, recorder)
    errors, pairs, start_time = [], [], None
    for event in sim.stream():
        start_time = event.true_time if start_time is None else start_time
        t = event.true_time - start_time
        if t > window[1]:
            break
        estimate = feed(engine, event.message)
        if event.kind != "scan" or t < window[0]:
            recorder.pairs.clear()
            continue
        truth = event.true_pose
        errors.append(np.hypot(estimate.x - truth.x, estimate.y - truth.y))
        if estimate.updated:
            pairs.extend(recorder.pairs)
        recorder.pairs.clear()
    stats = slide_statistics(pairs)
    stats["updates"] = len(pairs)
    stats["error_rms"] = float(np.sqrt(np.mean(np.square(errors))))
    stats["error_end"] = float(errors[-1])
    return stats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", default="hospital_wing:16", help="KIND:SEED of a gen world")
    parser.add_argument("--odometry", default="calibrated")
    parser.add_argument("--window", type=float, nargs=2, default=(40.0, 60.0), metavar="S")
    parser.add_argument("--config", nargs="+", default=["{}"], help="one JSON override each")
    args = parser.parse_args()
    print(f"gen:{args.world}, {args.odometry} odometry, scans from {args.window[0]:.0f} to "
          f"{args.window[1]:.0f} s")  # fmt: skip
    print("| config | updates | slide along mean / sd m | across sd m | heading sd deg | "
          "error RMS / at end m |")  # fmt: skip
    print("| --- | ---: | --- | ---: | ---: | --- |")
    for text in args.config:
        s = run(args.world, args.odometry, tuple(args.window), json.loads(text))
        print(
            f"| `{text}` | {s['updates']} | {s['along_mean']:+.3f} / {s['along_sd']:.3f} | "
            f"{s['across_sd']:.3f} | {s['turn_sd_deg']:.2f} | {s['error_rms']:.3f} / "
            f"{s['error_end']:.3f} |"
        )


if __name__ == "__main__":
    main()
