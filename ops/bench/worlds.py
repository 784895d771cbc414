"""SLAM accuracy over many generated worlds (issue 11): the distribution, not one lucky world.

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/worlds.py \
        [--worlds 40] [--first-seed 100] [--seeds 2] [--odometry calibrated uncalibrated]
        [--kinds hospital_wing office ring atrium] [--particles 30] [--jobs 4]
        [--config '{"filter": {"particles": 50}}'] [--people 0] [--dropout P]
        [--corridor 20 40] [--room-visits 2] [--duration 300] [--json out.json]
        [--ray HOST:PORT]

Seeds: **0-19 are for tuning, 100 and up for reports** (the default ``--first-seed 100``), so
that a setting tuned on some worlds is judged on others. World ``i`` (0-based) is
``gen:KIND:SEED`` with ``KIND = kinds[i % len(kinds)]`` and ``SEED = first_seed + i``; each is
driven ``--seeds`` times (noise seeds 0, 1, ...) with each odometry preset
(``slamcore.sim.scenario.ODOMETRY_PRESETS``: a calibrated and a worn, uncalibrated robot).

The worlds are kept small (corridors ``--corridor`` m, ``--room-visits`` rooms; the default
routes take 110 to 290 s, and a drive is cut at ``--duration`` s of simulated time) so that one
run takes well under a minute on one core. The
engine (``build_engine``, default config with ``--particles``, then ``--config`` overrides)
gets odometry, IMU and scans through ``feed`` as from a robot, as in ``engine_sim.py``.

Reported per odometry preset and per kind: ATE RMSE (m, unaligned: the simulator's odometry
frame is the world frame at the start) median, p90 and max; map error (distance of the final
map's occupied cells to the true walls, ``slamcore.eval.map_error``) mean and p95, medians over
runs; wall coverage (median); the share of consistent maps (map error p95 <= 0.10 m); wall time.
A markdown table goes to stdout, every run and the summary to ``--json``.

``--ray ADDRESS`` runs the drives as Ray tasks (1 CPU each) on that cluster instead of
``--jobs`` local processes (``ops/bench/fanout.py``); the results are the same.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.eval.ate import ate
from slamcore.eval.map_error import map_error
from slamcore.sim.generator import GENERATED_KINDS, GeneratorOptions, generate_world
from slamcore.sim.scenario import ODOMETRY_PRESETS, Scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from ops.bench.fanout import fan_out  # noqa: E402

#: A map is consistent when the 95th percentile of its cells' distance to true walls is below.
CONSISTENT_P95_M = 0.10
#: Occupied cells of the engine's map: probability at least this.
OCCUPIED_P = 0.65


def run_one(job: dict) -> dict:
    """One drive: ``job`` has kind, world_seed, seed, odometry, and the shared settings."""
    options = GeneratorOptions(corridor_m=tuple(job["corridor"]), room_visits=job["room_visits"])
    world = generate_world(job["kind"], job["world_seed"], options)
    scenario = Scenario(
        world.name, job["seed"], job["odometry"], job["lidar"], job["people"], job["dropout"]
    )
    sim = scenario.simulator(world)
    config = EngineConfig().with_overrides({"filter": {"particles": job["particles"]}})
    if job["overrides"]:
        config = config.with_overrides(job["overrides"])
    engine = build_engine(config, sim.laser_spec, job["seed"])
    estimates, truth = [], []
    started = time.perf_counter()
    # The drive ends with the route, or at the time limit (stream(duration_s) would keep the
    # robot standing at the route's end until then).
    end_time = sim.start_time + job["duration"]
    for event in sim.stream():
        if event.true_time > end_time:
            break
        estimate = feed(engine, event.message)
        if event.kind == "scan":
            t = event.message.timestamp
            estimates.append([t, estimate.x, estimate.y, estimate.theta])
            pose = event.true_pose
            truth.append([t, pose.x, pose.y, pose.theta])
    wall = time.perf_counter() - started
    grid = engine.occupancy_grid()
    error = map_error(
        grid.probabilities() >= OCCUPIED_P, grid.resolution, tuple(grid.origin),
        world.occupied, world.resolution, tuple(world.origin),
    )  # fmt: skip
    slam = ate(np.array(estimates), np.array(truth), align=False)
    final = ate(engine.trajectory(), np.array(truth), align=False)
    return {
        "world": world.name,
        "kind": job["kind"],
        "world_seed": job["world_seed"],
        "seed": job["seed"],
        "odometry": job["odometry"],
        "scans": len(estimates),
        "sim_s": truth[-1][0] - truth[0][0] if truth else 0.0,
        "wall_s": wall,
        "ate_rmse": slam.rmse,
        "ate_max": slam.max,
        "ate_final": final.rmse,
        "map_mean": error.mean,
        "map_p95": error.p95,
        "coverage": error.coverage,
    }


def summarise(runs: list[dict]) -> dict:
    """Distribution of a group of runs (see the module docstring)."""
    ate_rmse = np.array([r["ate_rmse"] for r in runs])
    p95 = np.array([r["map_p95"] for r in runs])
    return {
        "runs": len(runs),
        "ate_median": float(np.median(ate_rmse)),
        "ate_p90": float(np.percentile(ate_rmse, 90)),
        "ate_max": float(ate_rmse.max()),
        "final_median": float(np.median([r["ate_final"] for r in runs])),
        "final_p90": float(np.percentile([r["ate_final"] for r in runs], 90)),
        "map_mean_median": float(np.nanmedian([r["map_mean"] for r in runs])),
        "map_p95_median": float(np.nanmedian(p95)),
        "coverage_median": float(np.nanmedian([r["coverage"] for r in runs])),
        "consistent": float(np.mean(p95 <= CONSISTENT_P95_M)),
        "wall_s_total": float(sum(r["wall_s"] for r in runs)),
        "wall_s_median": float(np.median([r["wall_s"] for r in runs])),
    }


def markdown(groups: dict[str, dict]) -> str:
    lines = [
        "| group | runs | ATE median / p90 / max m | final trajectory ATE median / p90 m | "
        "map error mean / p95 m (median) | wall coverage | consistent maps | "
        "wall s total / median |",
        "| --- | ---: | --- | --- | --- | ---: | ---: | --- |",
    ]
    for name, s in groups.items():
        lines.append(
            f"| {name} | {s['runs']} | {s['ate_median']:.3f} / {s['ate_p90']:.3f} / "
            f"{s['ate_max']:.3f} | {s['final_median']:.3f} / {s['final_p90']:.3f} | "
            f"{s['map_mean_median']:.3f} / {s['map_p95_median']:.3f} | "
            f"{s['coverage_median']:.2f} | {100 * s['consistent']:.0f} % | "
            f"{s['wall_s_total']:.0f} / {s['wall_s_median']:.0f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", type=int, default=40, help="number of generated worlds")
    parser.add_argument(
        "--first-seed", type=int, default=100, help="world seed of the first world (0-19: tuning)"
    )
    parser.add_argument("--seeds", type=int, default=2, help="noise seeds per world and preset")
    parser.add_argument(
        "--odometry", nargs="+", default=list(ODOMETRY_PRESETS), choices=list(ODOMETRY_PRESETS)
    )
    parser.add_argument(
        "--kinds", nargs="+", default=list(GENERATED_KINDS), choices=list(GENERATED_KINDS)
    )
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--config", default=None, help="engine config overrides as JSON")
    parser.add_argument("--lidar", default="tim781")
    parser.add_argument("--people", type=int, default=0, help="people walking beside the route")
    parser.add_argument("--dropout", type=float, default=None, help="beam dropout probability")
    parser.add_argument("--corridor", type=float, nargs=2, default=(20.0, 40.0), metavar="M")
    parser.add_argument("--room-visits", type=int, default=2)
    parser.add_argument("--duration", type=float, default=300.0, help="most simulated s a drive")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--ray", metavar="ADDRESS", help="run the drives as Ray tasks there")
    parser.add_argument("--json", type=Path, default=Path("worlds_bench.json"))
    args = parser.parse_args()
    shared = {
        "particles": args.particles,
        "overrides": json.loads(args.config) if args.config else None,
        "lidar": args.lidar,
        "people": args.people,
        "dropout": args.dropout,
        "corridor": list(args.corridor),
        "room_visits": args.room_visits,
        "duration": args.duration,
    }
    jobs = [
        {
            **shared,
            "kind": args.kinds[i % len(args.kinds)],
            "world_seed": args.first_seed + i,
            "seed": seed,
            "odometry": odometry,
        }
        for i in range(args.worlds)
        for seed in range(args.seeds)
        for odometry in args.odometry
    ]
    started = time.perf_counter()
    runs = list(fan_out(run_one, jobs, ray_address=args.ray, processes=args.jobs))
    runs.sort(key=lambda r: (r["world_seed"], r["seed"], r["odometry"]))
    groups = {"all": summarise(runs)}
    for key in ("odometry", "kind"):
        for value in sorted({r[key] for r in runs}):
            groups[f"{key} {value}"] = summarise([r for r in runs if r[key] == value])
    print("| world | seed | odometry | scans | sim s | wall s | ATE RMSE / max m | "
          "map error mean / p95 m | wall coverage |")  # fmt: skip
    print("| --- | ---: | --- | ---: | ---: | ---: | --- | --- | ---: |")
    for r in runs:
        print(
            f"| {r['world']} | {r['seed']} | {r['odometry']} | {r['scans']} | {r['sim_s']:.0f} | "
            f"{r['wall_s']:.0f} | {r['ate_rmse']:.3f} / {r['ate_max']:.3f} | "
            f"{r['map_mean']:.3f} / {r['map_p95']:.3f} | {r['coverage']:.2f} |"
        )
    print()
    print(markdown(groups))
    where = f"Ray tasks on {args.ray}" if args.ray else f"{args.jobs} job(s)"
    print(f"\n{len(runs)} runs in {time.perf_counter() - started:.0f} s with {where}")
    args.json.write_text(json.dumps({"settings": vars(args) | {"json": str(args.json)},
                                     "summary": groups, "runs": runs}, indent=1))  # fmt: skip
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
