"""Ablation of the seed papers' filter variants (issue 5).

Runs the baseline filter, each method alone and all together over worlds, particle counts and
seeds; appends one JSON line per run to ``--results`` (a run already there is skipped, so an
interrupted study resumes), and ``--report`` turns the lines into markdown tables and plots.

Simulated worlds: ATE RMSE (SE(2)-aligned, translation, m) against the simulator's truth and the
map error of the best particle's map against the true walls (after the same alignment).
Real logs: the relations error of Kuemmerle et al. 2009 (``intel``: the rawodom file with exact
stamps; ``fr079``: the GMapping-corrected log, which carries no raw odometry, with its odometry
perturbed as ``slam perturb --seed s+1`` does for run seed s).

Run (the commands of ablation v2 are in docs/benchmarks.md, issue 5), e.g.:
  NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/ablation.py \
      --worlds corridor loop --particles 30 --seeds 0 1 2 3 4 --methods baseline hessian_prior
  ... --report   # tables and plots from the results file
  ... --ray HOST:PORT   # the runs as Ray tasks (1 CPU each) on that cluster (ops/bench/fanout.py)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np
from ablation_report import write_report

import slamcore.engine
from slamcore.datasets import datasets_dir
from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig, VariantsConfig
from slamcore.engine.protocol import feed
from slamcore.engine.replay import replay_log
from slamcore.eval import ate, map_error, score_relations
from slamcore.grid import save_png
from slamcore.io.perturb import OdometryDrift, perturb_log
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from ops.bench.fanout import fan_out  # noqa: E402

SIM_WORLDS = ("hospital", "corridor", "loop")
REAL_LOGS = {
    "intel": ("intel/intel-910-rawodom.clf", "intel/intel.relations", 0.0, 0.0),
    "fr079": ("fr079/fr079-corrected.log", "fr079/fr079.relations", 1211.40, 0.12),
}
METHODS: dict[str, dict] = {
    "baseline": {},
    "truncated": {"engine": {"filter": {"resampling": "truncated"}}},
    "truncated_faithful": {"engine": {"filter": {"resampling": "truncated_faithful"}}},
    "apso": {"apso": {"enabled": True}},
    "apso_corrected": {"apso": {"enabled": True, "c2": 0.0, "min_gain": 1.0}},
    "apso_resampling": {"apso": {"at_resampling": True}},
    "apso_both": {"apso": {"enabled": True, "at_resampling": True}},
    "hessian_odom_truncated": {
        "engine": {"filter": {"resampling": "truncated"}},
        "degradation": "hessian",
        "compensation": "corrected",
    },
    "mlp_phi": {"degradation": "mlp", "compensation": "faithful"},
    "mlp_faithful_phi": {"degradation": "mlp_faithful", "compensation": "faithful"},
    "mlp_tempered": {"degradation": "mlp", "compensation": "tempered"},
    "mlp_odom": {"degradation": "mlp", "compensation": "corrected"},
    "hessian_odom": {"degradation": "hessian", "compensation": "corrected"},
    "all_faithful": {
        "engine": {"filter": {"resampling": "truncated_faithful"}},
        "apso": {"enabled": True},
        "degradation": "mlp_faithful",
        "compensation": "faithful",
    },
    "all_corrected": {
        "engine": {"filter": {"resampling": "truncated"}},
        "apso": {"enabled": True},
        "degradation": "hessian",
        "compensation": "corrected",
    },
    # A maximum a posteriori scan match: the odometry motion model as the match's prior,
    # always (odom_prior, an engine option) or scaled by a detector's degree (*_prior).
    "odom_prior": {"engine": {"matcher": {"motion_prior": 3.0, "motion_prior_gate": 1.0}}},
    "hessian_prior": {"degradation": "hessian", "compensation": "prior"},
    "mlp_prior": {"degradation": "mlp", "compensation": "prior"},
    "hessian_prior_apso": {
        "degradation": "hessian",
        "compensation": "prior",
        "apso": {"enabled": True},
    },
}
PERTURBED_LOGS = ("fr079",)
"""Logs whose odometry is GMapping's corrected poses: run seed s replays them with the odometry
drift of ``slam perturb --seed s+1`` (the default model; issue 3 used perturb seeds 1 to 5)."""
PERTURBED_DIR = Path("artifacts/ablation/logs")
CONSISTENT_MAP_MEAN_M = 0.10
"""A map is called consistent when its occupied cells lie on average within this of a wall."""


def _engine_config(particles: int, method: str = "baseline"):
    config = EngineConfig().with_overrides(METHODS[method].get("engine", {}))
    config.filter.particles = particles
    return config


def _variants(method: str) -> VariantsConfig:
    return VariantsConfig.model_validate(
        {key: value for key, value in METHODS[method].items() if key != "engine"}
    )


def make_method_engine(method: str, particles: int, laser, seed: int):
    """The engine of ``method`` (a :data:`METHODS` name) with ``particles`` particles."""
    config = _engine_config(particles, method).model_copy(update={"variants": _variants(method)})
    return build_engine(config, laser, seed, record_matches=True)


def run_sim(
    world_name: str, method: str, particles: int, seed: int, maps_dir: Path | None = None
) -> dict:
    world = make_world(world_name, seed=seed)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=seed)
    engine = make_method_engine(method, particles, sim.laser_spec, seed)
    truth = []
    wall = 0.0
    cpu = 0.0
    for event in sim.stream():
        started, cpu_started = time.perf_counter(), time.process_time()
        feed(engine, event.message)
        if event.kind == "scan":
            pose = event.true_pose
            truth.append((event.message.timestamp, pose.x, pose.y, pose.theta))
        wall += time.perf_counter() - started
        cpu += time.process_time() - cpu_started
    result = ate(engine.trajectory(), np.array(truth))
    grid = engine.occupancy_grid()
    map_result = _map_error(grid, result.alignment, world)
    if maps_dir is not None:
        maps_dir.mkdir(parents=True, exist_ok=True)
        save_png(grid, maps_dir / f"{world_name}_{method}_{particles}_{seed}.png", crop=True)
    out = {
        "ate_rmse_m": float(result.translation.rmse),
        "ate_max_m": float(result.translation.max),
        "map_mean_m": float(map_result.mean),
        "map_coverage": float(map_result.coverage),
        "consistent": bool(map_result.mean <= CONSISTENT_MAP_MEAN_M),
    }
    return out | _common(engine, wall) | {"cpu_s": round(cpu, 2)}


def _map_error(grid, alignment, world):
    """Map error of ``grid`` moved into the world frame by ``alignment``, on the world's grid."""
    rows, cols = np.nonzero(grid.occupied())
    x = grid.origin[0] + (cols + 0.5) * grid.resolution
    y = grid.origin[1] + (rows + 0.5) * grid.resolution
    c, s = np.cos(alignment.theta), np.sin(alignment.theta)
    wx, wy = c * x - s * y + alignment.x, s * x + c * y + alignment.y
    h, w = world.occupied.shape
    col = np.floor((wx - world.origin[0]) / world.resolution).astype(np.int64)
    row = np.floor((wy - world.origin[1]) / world.resolution).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    estimated = np.zeros((h, w), dtype=bool)
    estimated[row[inside], col[inside]] = True
    origin = tuple(world.origin)
    return map_error(estimated, world.resolution, origin, world.occupied, world.resolution, origin)


def run_log(log: str, method: str, particles: int, seed: int, maps_dir=None) -> dict:
    root = datasets_dir()
    if root is None:
        raise SystemExit("datasets not found (set SLAM_DATASETS)")
    log_path, relations, offset, tolerance = REAL_LOGS[log]
    source = root / log_path
    if log in PERTURBED_LOGS:
        source = _perturbed(source, seed + 1)
    engine = make_method_engine(method, particles, None, seed)
    cpu_started = time.process_time()
    stats = replay_log(engine, source)
    cpu = time.process_time() - cpu_started
    scored = score_relations(engine.trajectory(), root / relations, offset, tolerance)
    return (
        {
            "relations_trans_mean_m": float(scored.trans_mean),
            "relations_trans_std_m": float(scored.trans_std),
            "relations_rot_mean_deg": float(scored.rot_mean_deg),
            "relations_matched": int(scored.n_matched),
        }
        | _common(engine, stats.wall_s)
        | {"cpu_s": round(cpu, 2)}
    )


def _perturbed(source: Path, perturb_seed: int) -> Path:
    """``source`` with the default odometry drift of ``slam perturb --seed perturb_seed``."""
    destination = PERTURBED_DIR / f"{source.stem}-p{perturb_seed}.log"
    if not destination.exists():
        PERTURBED_DIR.mkdir(parents=True, exist_ok=True)
        partial = destination.with_suffix(".partial")
        perturb_log(source, partial, OdometryDrift(), perturb_seed)
        partial.rename(destination)
    return destination


def _common(engine, wall: float) -> dict:
    monitor = engine.degradation_monitor  # detector "off" for the baseline: no latencies
    latencies = np.array(monitor.latencies if monitor else []) * 1e3
    history = monitor.history if monitor else []
    refine = engine.proposal.refine
    refiners = getattr(refine, "refiners", [refine])
    gains = [g for r in refiners for g in getattr(r, "gains", [])]
    return {
        "wall_s": round(wall, 2),
        "updates": int(engine.step),
        "resamples": int(engine.n_resamples),
        "detector_ms_median": float(np.median(latencies)) if latencies.size else None,
        "degree_mean": float(np.mean(history)) if history else None,
        "apso_gain_mean": float(np.mean(gains)) if gains else None,
    }


ENGINE_FILES = (
    "slam.py", "proposal.py", "resampling.py", "config.py", "matcher.py", "motion.py",
    "tracking.py", "particles.py", "tilemap.py", "_match_kernels.py", "_map_kernels.py",
)  # fmt: skip


def engine_version() -> str:
    """Short hash of the engine's source (the engine changed while this study ran)."""
    root = Path(slamcore.engine.__file__).parent
    digest = hashlib.sha1()
    for name in ENGINE_FILES:
        path = root / name
        if path.exists():
            digest.update(path.read_bytes())
    return digest.hexdigest()[:8]


def _done(path: Path) -> set[tuple]:
    if not path.exists():
        return set()
    keys = set()
    for line in path.read_text().splitlines():
        row = json.loads(line)
        keys.add((row["world"], row["method"], row["particles"], row["seed"]))
    return keys


def run_one(job: dict) -> dict:
    """One run of the matrix: ``job`` has world, method, particles, seed and maps_dir."""
    row = {key: job[key] for key in ("world", "method", "particles", "seed")}
    row["engine"] = engine_version()
    runner = run_log if job["world"] in REAL_LOGS else run_sim
    maps_dir = Path(job["maps_dir"])
    return row | runner(job["world"], job["method"], job["particles"], job["seed"], maps_dir)


def run_matrix(args) -> None:
    """Every run not yet in ``--results``, here in turn or as Ray tasks (``--ray``); each row
    is appended as it finishes."""
    done = _done(args.results)
    args.results.parent.mkdir(parents=True, exist_ok=True)
    methods = list(METHODS) if args.methods == ["all"] else args.methods
    maps_dir = str((args.results.parent / "maps").resolve())
    jobs = [
        {"world": world, "method": method, "particles": particles, "seed": seed,
         "maps_dir": maps_dir}
        for seed in args.seeds
        for particles in args.particles
        for world in args.worlds
        for method in methods
        if (world, method, particles, seed) not in done
    ]  # fmt: skip
    for row in fan_out(run_one, jobs, ray_address=args.ray):
        print(json.dumps(row), flush=True)
        with args.results.open("a") as out:
            out.write(json.dumps(row) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=list(SIM_WORLDS) + list(REAL_LOGS))
    parser.add_argument("--particles", type=int, nargs="+", default=[10, 15, 30, 80])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--methods", nargs="+", default=["all"], help=f"of {list(METHODS)}")
    parser.add_argument("--quick", action="store_true", help="corridor, 30 particles, seed 0")
    parser.add_argument("--results", type=Path, default=Path("artifacts/ablation/results.jsonl"))
    parser.add_argument("--report", action="store_true", help="tables + plots from --results")
    parser.add_argument("--ray", metavar="ADDRESS", help="run the matrix as Ray tasks there")
    args = parser.parse_args()
    if args.report:
        write_report(args.results)
        return
    if args.quick:
        args.worlds, args.particles, args.seeds = ["corridor"], [30], [0]
    print(f"# {time.strftime('%Y-%m-%d %H:%M:%S %Z')} on {platform.machine()}", flush=True)
    run_matrix(args)


if __name__ == "__main__":
    main()
