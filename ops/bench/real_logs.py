"""The engine on all nine shared real logs: accuracy, time, peak RSS and a picture of each map.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/real_logs.py \\
        [--logs intel fr079 ...] [--seeds 0] [--particles 30] [--config '{"laser": {...}}'] \\
        [--maps docs/img/maps] [--json out.json]

What each log is scored against (the inputs use only the odometry fields):

- ``intel``: the raw-odometry log, relations metric (97 relations within 1 ms);
- ``fr079``: the corrected log drifted with ``slam perturb --seed s+1``, relations metric;
- ``csail``: the raw-odometry log, ATE against GMapping's corrected poses (its logged poses);
- ``aces`` and the five ``radish-more`` buildings: the corrected log drifted with
  ``slam perturb --seed s+1``, ATE (SE(2)-aligned) against the corrected poses, which are
  GMapping's answer, not ground truth.

Each run is its own process, so that its peak RSS (``ru_maxrss``, numba runtime included,
read when the replay ends, before scoring and drawing) is its own. The child runs as ``slam
replay`` does: glibc's malloc thresholds pinned (:func:`slamcore._memory.pin_malloc_thresholds`)
and LLVM's code pages released once the kernels are loaded (``--keep-code`` keeps them). The
map of each run is written as ``NAME_sS.png`` with the trajectory drawn on it.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from slamcore._memory import pin_malloc_thresholds, process_memory
from slamcore.datasets import datasets_dir
from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.replay import laser_spec_from_log, replay_log
from slamcore.eval.ate import ate
from slamcore.eval.relations import score_relations
from slamcore.grid.image import save_png
from slamcore.io.carmen import log_trajectory
from slamcore.io.perturb import OdometryDrift, perturb_log

# name: (input log, drift its odometry?)
LOGS: dict[str, tuple[str, bool]] = {
    "intel": ("intel/intel-910-rawodom.clf", False),
    "fr079": ("fr079/fr079-corrected.log", True),
    "csail": ("mit-csail/csail-406-rawodom.clf", False),
    "aces": ("aces/aces-corrected.log", True),
    "acapulco": ("radish-more/acapulco-corrected.log.gz", True),
    "belgioioso": ("radish-more/belgioioso-corrected-retimed.log.gz", True),
    "edmonton": ("radish-more/edmonton-corrected.log.gz", True),
    "fhw": ("radish-more/fhw-corrected.log.gz", True),
    "freiburg-campus": ("radish-more/freiburg-campus-corrected-retimed.log.gz", True),
}
# Relations files (file, offset s, tolerance s); every other log is scored by ATE against the
# corrected poses its lines log (FLASER x y theta; the CSAIL raw-odometry file logs them too).
RELATIONS = {
    "intel": ("intel/intel.relations", 0.0, 0.001),
    "fr079": ("fr079/fr079.relations", 1211.40, 0.12),
}


def run_one(
    name: str, seed: int, particles: int, overrides: dict, maps: Path | None, keep_code: bool
) -> dict:
    """Replay one log in this process and score it."""
    root = datasets_dir()
    source, drift = LOGS[name]
    with tempfile.TemporaryDirectory() as tmp:
        log = root / source
        if drift:
            log = Path(tmp) / f"{name}-perturbed.log"
            perturb_log(root / source, log, OdometryDrift(), seed + 1)
        config = EngineConfig().with_overrides(
            {**overrides, "filter": {**overrides.get("filter", {}), "particles": particles}}
        )
        engine = build_engine(config, laser_spec_from_log(log), seed)
        started = time.perf_counter()
        stats = replay_log(engine, log, release_code=not keep_code)
        wall = time.perf_counter() - started
        peak_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before scoring
        end_memory = process_memory()
    trajectory = engine.trajectory()
    result = {
        "log": name,
        "seed": seed,
        "particles": particles,
        "scans": stats.scans,
        "wall_s": round(wall, 2),
        "update_p99_ms": round(stats.percentile_ms("update", 99), 1),
        "updates": stats.updates,
        "update_total_s": round(sum(stats.update_times), 2),
        "tracking_total_s": round(sum(stats.tracking_times), 2),
        "map_mib": round(engine.maps.memory_bytes() / 2**20, 1),
    }
    closing = engine.loop_closing
    if closing is not None:
        if closing.background:
            closing.wait()
        result["closures"] = len(closing.closer.closures)
        result["graph_nodes"] = closing.closer.n_nodes
        result["graph_mib"] = round(closing.memory_bytes() / 2**20, 1)
    if name in RELATIONS:
        relations, offset, tolerance = RELATIONS[name]
        scored = score_relations(trajectory, root / relations, offset, tolerance)
        result.update(metric="relations", error_m=scored.trans_mean, error_std=scored.trans_std)
        result["matched"] = scored.n_matched
    else:
        truth = log_trajectory(root / source, pose="logged")
        scored = ate(trajectory, truth, align=True, max_dt=0.05)
        result.update(metric="ate_rmse", error_m=scored.translation.rmse)
        result.update(error_max=scored.translation.max, matched=scored.n_matched)
    if maps is not None:
        picture = maps / f"{name}_s{seed}.png"
        save_png(engine.occupancy_grid(), picture, crop=True, trajectory=trajectory[:, 1:3])
        result["map_png"] = str(picture)
    result["peak_rss_mib"] = round(peak_rss, 1)
    result["end_anon_mib"] = round(end_memory.get("anon", float("nan")), 1)
    result["end_file_mib"] = round(end_memory.get("file", float("nan")), 1)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", nargs="+", default=list(LOGS), choices=list(LOGS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--config", default="{}", help="JSON overrides of EngineConfig")
    parser.add_argument("--maps", type=Path, default=None, help="folder for the map PNGs")
    parser.add_argument("--json", type=Path, default=None, help="write all results here")
    parser.add_argument(
        "--keep-code", action="store_true", help="keep LLVM's code pages resident (no release)"
    )
    parser.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if datasets_dir() is None:
        raise SystemExit("datasets not found (set SLAM_DATASETS)")
    overrides = json.loads(args.config)
    if args.single:  # the child: one log, one seed, one JSON line
        pin_malloc_thresholds()
        result = run_one(
            args.logs[0], args.seeds[0], args.particles, overrides, args.maps, args.keep_code
        )
        print(json.dumps(result))
        return
    results = []
    print("| log | seed | metric | error [m] | max [m] | wall [s] | update p99 [ms] | "
          "map [MiB] | peak RSS [MiB] |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in args.logs:
        for seed in args.seeds:
            command = [sys.executable, __file__, "--single", "--logs", name, "--seeds", str(seed)]
            command += ["--particles", str(args.particles), "--config", args.config]
            command += ["--keep-code"] if args.keep_code else []
            if args.maps is not None:
                command += ["--maps", str(args.maps)]
            done = subprocess.run(command, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                print(f"| {name} | {seed} | failed: {done.stderr.strip().splitlines()[-1]} |")
                continue
            row = json.loads(done.stdout.strip().splitlines()[-1])
            results.append(row)
            print(
                f"| {name} | {seed} | {row['metric']} | {row['error_m']:.3f} | "
                f"{row.get('error_max', float('nan')):.3f} | {row['wall_s']:.1f} | "
                f"{row['update_p99_ms']:.0f} | {row['map_mib']:.0f} | {row['peak_rss_mib']:.0f} |"
                + (
                    f" closures {row['closures']}, {row['graph_nodes']} nodes, graph "
                    f"{row['graph_mib']:.1f} MiB |"
                    if "closures" in row
                    else ""
                ),
                flush=True,
            )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
