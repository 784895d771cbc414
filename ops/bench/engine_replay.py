"""Benchmark the SLAM engine on a CARMEN log: accuracy (relations), speed, memory.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/engine_replay.py \\
        intel/intel-910-rawodom.clf --relations intel/intel.relations --particles 30 --seeds 0

Paths are relative to the datasets folder (``slamcore.datasets.datasets_dir()``) unless they
exist as given. JIT compilation is excluded from the timed run: a short warm-up replay (first
``--warmup`` scans, its own engine) compiles every kernel first and its time is reported as
``compile_s``. ``cpu_s`` and the ``*_cpu_*`` percentiles are process CPU time: on a shared,
oversubscribed machine they estimate the uncontended wall time better than the wall clock
(they count every thread, so they over- rather than under-estimate). Peak RSS is the process
maximum (``ru_maxrss``): run one configuration per process when comparing memory.
Prints one JSON line per seed and a summary line.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np

from slamcore.datasets import datasets_dir
from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.replay import replay_log
from slamcore.eval.relations import score_relations
from slamcore.grid import save_png


def resolve(path: str) -> Path:
    candidate = Path(path)
    if candidate.exists():
        return candidate
    root = datasets_dir()
    if root is None:
        sys.exit(f"{path}: not found and no datasets folder")
    return root / path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log")
    parser.add_argument("--relations")
    parser.add_argument("--offset", type=float, default=0.0)
    parser.add_argument("--tol", type=float, default=0.0)
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--seeds", default="0", help="comma-separated seeds")
    parser.add_argument("--override", default="{}", help="JSON overrides of EngineConfig")
    parser.add_argument("--config", help="EngineConfig YAML")
    parser.add_argument("--warmup", type=int, default=15, help="scans of the JIT warm-up run")
    parser.add_argument("--max-scans", type=int)
    parser.add_argument("--png", help="write the last seed's map PNG here")
    args = parser.parse_args()

    log = resolve(args.log)
    config = EngineConfig.from_yaml(args.config) if args.config else EngineConfig()
    config = config.with_overrides(json.loads(args.override))
    config = config.with_overrides({"filter": {"particles": args.particles}})

    started = time.perf_counter()
    replay_log(build_engine(config, seed=0), log, max_scans=args.warmup)
    compile_s = time.perf_counter() - started

    results = []
    engine = None
    for seed in (int(s) for s in args.seeds.split(",")):
        engine = build_engine(config, seed=seed)
        cpu_started = time.process_time()
        stats = replay_log(engine, log, max_scans=args.max_scans)
        cpu_s = time.process_time() - cpu_started
        row = {
            "log": args.log,
            "particles": args.particles,
            "seed": seed,
            "scans": stats.scans,
            "updates": stats.updates,
            "resamples": engine.n_resamples,
            "wall_s": round(stats.wall_s, 2),
            "cpu_s": round(cpu_s, 2),
            "compile_s": round(compile_s, 2),
            "scans_per_s": round(stats.scans / stats.wall_s, 1),
            "realtime_factor": round(stats.log_duration_s / stats.wall_s, 1),
            "update_p50_ms": round(stats.percentile_ms("update", 50), 2),
            "update_p99_ms": round(stats.percentile_ms("update", 99), 2),
            "tracking_p50_ms": round(stats.percentile_ms("tracking", 50), 2),
            "tracking_p99_ms": round(stats.percentile_ms("tracking", 99), 2),
            "update_cpu_p50_ms": round(stats.percentile_ms("update", 50, cpu=True), 2),
            "update_cpu_p99_ms": round(stats.percentile_ms("update", 99, cpu=True), 2),
            "tracking_cpu_p50_ms": round(stats.percentile_ms("tracking", 50, cpu=True), 2),
            "tracking_cpu_p99_ms": round(stats.percentile_ms("tracking", 99, cpu=True), 2),
            "map_mib": round(engine.maps.memory_bytes() / 2**20, 1),
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        }
        if args.relations:
            result = score_relations(
                engine.trajectory(), resolve(args.relations), args.offset, args.tol
            )
            row.update(
                relations=f"{result.n_matched}/{result.n_total}",
                trans_mean=round(result.trans_mean, 4),
                trans_std=round(result.trans_std, 4),
                rot_mean_deg=round(result.rot_mean_deg, 3),
                rot_std_deg=round(result.rot_std_deg, 3),
            )
        results.append(row)
        print(json.dumps(row), flush=True)
    if args.png and engine is not None:
        save_png(engine.occupancy_grid(), args.png, crop=True)
    if args.relations and len(results) > 1:
        means = np.array([r["trans_mean"] for r in results])
        rots = np.array([r["rot_mean_deg"] for r in results])
        print(
            json.dumps(
                {
                    "summary": args.log,
                    "seeds": len(results),
                    "trans_mean_of_means": round(float(means.mean()), 4),
                    "trans_spread_std": round(float(means.std()), 4),
                    "trans_min": round(float(means.min()), 4),
                    "trans_max": round(float(means.max()), 4),
                    "rot_mean_of_means_deg": round(float(rots.mean()), 3),
                }
            )
        )


if __name__ == "__main__":
    main()
