"""Benchmark of the engine's tiled maps and scan matchers: accuracy and speed.

Accuracy: a simulated hospital run with exact ground truth (sick_lms, 180 beams, 1 cm range
noise). Scans are taken every 0.3 m or 0.2 rad; each one is matched against the map of the
earlier scans (inserted at their true poses) from a start perturbed uniformly by +-0.15 m and
+-4 deg ("small") and by +-0.3 m, +-8 deg ("large"); the error is the distance to the truth.
Real data: the same on Intel with GMapping's corrected poses as the reference.

Speed (single thread, JIT excluded): one match (tracking), 30 particles matched in one call,
30 x 27 log-likelihoods in one call, and inserting one scan into 30 particle maps (whose maps
really differ: each inserts at its own jittered pose, with a resampling every 10 scans);
p50 and p99 of wall and thread CPU time, for tiles of 16, 32 and 64 cells.

    .venv/bin/python ops/bench/matcher.py [--scans 150] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from slamcore.datasets import dataset_file
from slamcore.engine.matcher import ScanMatcher
from slamcore.engine.tilemap import TiledMapSet
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

METHODS = {
    "gauss_newton": dict(method="gauss_newton"),
    "hill_climb": dict(method="hill_climb"),
    "correlative": dict(method="correlative"),
    "gauss_newton_no_prior": dict(method="gauss_newton", prior_sigma=(0.0, 0.0)),
}


def simulated_scans(max_scans: int, seed: int = 0):
    """(true laser poses (n, 3), ranges (n, 180), angles, range_max) of a hospital run."""
    world = make_world("hospital", seed=seed)
    lidar = LIDAR_PRESETS["sick_lms"]
    sim = Simulator(world, lidar=lidar, seed=seed)
    poses, scans, last = [], [], None
    for event in sim.stream():
        if event.kind != "scan":
            continue
        pose = event.true_pose.as_array()
        if last is not None:
            moved = math.hypot(*(pose[:2] - last[:2]))
            turned = abs((pose[2] - last[2] + math.pi) % (2 * math.pi) - math.pi)
            if moved < 0.3 and turned < 0.2:
                continue
        last = pose
        poses.append(pose)  # the sick_lms mount is the identity: base pose = laser pose
        scans.append(np.asarray(event.message.ranges, np.float32))
        if len(poses) >= max_scans:
            break
    return np.array(poses), np.array(scans), lidar.spec.angles(), lidar.range_max


def intel_scans(max_scans: int):
    path = dataset_file("intel/intel-910-rawodom.clf")
    if path is None:
        return None
    poses, scans = [], []
    with open(path) as log:
        for line in log:
            fields = line.split()
            if fields and fields[0] == "FLASER":
                n = int(fields[1])
                scans.append(np.array(fields[2 : 2 + n], np.float32))
                poses.append(np.array(fields[2 + n : 5 + n], np.float64))
                if len(poses) >= max_scans:
                    break
    ranges = np.array(scans)
    ranges[ranges >= 81.0] = np.inf
    return np.array(poses), ranges, np.linspace(-math.pi / 2, math.pi / 2, ranges.shape[1]), 81.9


def points_of(ranges, angles, range_max):
    ok = np.isfinite(ranges) & (ranges > 0.05) & (ranges < range_max)
    r = ranges[ok].astype(np.float64)
    return np.column_stack((r * np.cos(angles[ok]), r * np.sin(angles[ok])))


def accuracy(data, warmup: int, seed: int = 1) -> dict:
    poses, ranges, angles, range_max = data
    rng = np.random.default_rng(seed)
    maps = TiledMapSet(1)
    matchers = {name: ScanMatcher(**kw) for name, kw in METHODS.items()}
    errors = {(name, size): [] for name in METHODS for size in ("small", "large")}
    for k in range(len(poses)):
        if k >= warmup:
            points = points_of(ranges[k], angles, range_max)
            for size, (lin, ang) in {"small": (0.15, 4.0), "large": (0.3, 8.0)}.items():
                start = poses[k] + rng.uniform(-1, 1, 3) * [lin, lin, math.radians(ang)]
                for name, matcher in matchers.items():
                    result = matcher.match(maps, 0, start, points)
                    dt = math.remainder(result.pose[2] - poses[k, 2], 2 * math.pi)
                    errors[(name, size)].append(
                        (math.hypot(*(result.pose[:2] - poses[k, :2])), abs(dt), result.ok)
                    )
        maps.insert_scans(poses[k : k + 1], ranges[k], angles, 0.0, range_max, 0.0, None, 30.0)
    report = {}
    for (name, size), rows in errors.items():
        e = np.array(rows)
        report[f"{name}/{size}"] = {
            "n": len(rows),
            "trans_median_m": float(np.median(e[:, 0])),
            "trans_p90_m": float(np.percentile(e[:, 0], 90)),
            "rot_median_deg": float(np.degrees(np.median(e[:, 1]))),
            "failures_over_10cm": int(np.sum(e[:, 0] > 0.10)),
            "ok_rate": float(np.mean(e[:, 2])),
        }
    return report


def percentiles(samples) -> dict:
    """p50/p99 of wall time and of this thread's CPU time (ms).

    The CPU time leaves out the time the thread waited for a core, which on a shared machine
    is most of the wall-time tail.
    """
    wall = np.array([w for w, _ in samples]) * 1e3
    cpu = np.array([c for _, c in samples]) * 1e3
    return {
        "wall_p50_ms": float(np.percentile(wall, 50)),
        "wall_p99_ms": float(np.percentile(wall, 99)),
        "cpu_p50_ms": float(np.percentile(cpu, 50)),
        "cpu_p99_ms": float(np.percentile(cpu, 99)),
    }


class Timer:
    """Context manager appending (wall s, thread CPU s) to a list."""

    def __init__(self, samples: list) -> None:
        self.samples = samples

    def __enter__(self):
        self.wall, self.cpu = time.perf_counter(), time.thread_time()

    def __exit__(self, *exc):
        self.samples.append((time.perf_counter() - self.wall, time.thread_time() - self.cpu))


def speed(data, tile_size: int = 32, n_particles: int = 30, k_samples: int = 27, seed: int = 2):
    """Particle maps that really differ (each particle inserts at its own jittered pose)."""
    poses, ranges, angles, range_max = data
    rng = np.random.default_rng(seed)
    maps = TiledMapSet(n_particles, tile_size=tile_size)
    timings = {"insert_30": [], "tracking_match": []}
    timings.update({f"match_all_30/{name}": [] for name in METHODS if name != "correlative"})
    timings[f"log_likelihood_all_30x{k_samples}"] = []
    matchers = {name: ScanMatcher(**kw) for name, kw in METHODS.items() if name != "correlative"}
    tracking = ScanMatcher()
    for k in range(len(poses)):
        jitter = rng.normal(0, [0.01, 0.01, 0.003], (n_particles, 3))
        particle_poses = poses[k] + jitter
        if k >= 10:
            points = points_of(ranges[k], angles, range_max)
            starts = particle_poses + rng.normal(0, [0.05, 0.05, 0.02], (n_particles, 3))
            for name, matcher in matchers.items():
                with Timer(timings[f"match_all_30/{name}"]):
                    matcher.match_all(maps, starts, points)
            with Timer(timings["tracking_match"]):
                tracking.match(maps, 0, starts[0], points)
            candidates = starts[:, None, :] + rng.normal(0, 0.01, (n_particles, k_samples, 3))
            with Timer(timings[f"log_likelihood_all_30x{k_samples}"]):
                tracking.log_likelihood_all(maps, candidates, points)
        with Timer(timings["insert_30"]):
            maps.insert_scans(particle_poses, ranges[k], angles, 0.0, range_max, 0.0, None, 30.0)
        if k % 10 == 9:  # resample now and then, as the filter would
            maps.resample(np.sort(rng.integers(0, n_particles, n_particles)))
    report = {name: percentiles(samples) for name, samples in timings.items()}
    single = TiledMapSet(1, tile_size=tile_size)
    for k in range(len(poses)):
        single.insert_scans(poses[k : k + 1], ranges[k], angles, 0.0, range_max, 0.0, None, 30.0)
    report["memory"] = {
        "one_particle_bytes": single.memory_bytes(),
        f"{n_particles}_particles_bytes": maps.memory_bytes(),
        "one_particle_live_tiles": single.n_live_tiles,
        f"{n_particles}_particles_live_tiles": maps.n_live_tiles,
    }
    return report


def tracking_speed(data, seed: int = 3) -> dict:
    """One match per scan against a single map, per method (the tracking case)."""
    poses, ranges, angles, range_max = data
    rng = np.random.default_rng(seed)
    maps = TiledMapSet(1)
    matchers = {name: ScanMatcher(**kw) for name, kw in METHODS.items()}
    timings = {name: [] for name in METHODS}
    for k in range(len(poses)):
        if k >= 10:
            points = points_of(ranges[k], angles, range_max)
            start = poses[k] + rng.normal(0, [0.05, 0.05, 0.02])
            for name, matcher in matchers.items():
                with Timer(timings[name]):
                    matcher.match(maps, 0, start, points)
        maps.insert_scans(poses[k : k + 1], ranges[k], angles, 0.0, range_max, 0.0, None, 30.0)
    return {name: percentiles(samples) for name, samples in timings.items()}


def engine_share(max_scans: int = 200) -> dict:
    """The engine (E2's SlamEngine) on Intel with tiles of 32 and 64: update CPU time and the
    time spent in this part's kernels per update (cProfile, wall)."""
    import cProfile
    import pstats

    from slamcore.engine.build import build_engine
    from slamcore.engine.config import EngineConfig
    from slamcore.engine.replay import replay_log

    path = dataset_file("intel/intel-910-rawodom.clf")
    if path is None:
        return {}
    report = {}
    for tile_size in (32, 64):
        config = EngineConfig()
        config = config.model_copy(
            update={"map": config.map.model_copy(update={"tile_size": tile_size})}
        )
        replay_log(build_engine(config, seed=0), path, max_scans=20)  # compile
        engine = build_engine(config, seed=0)
        profiler = cProfile.Profile()
        profiler.enable()
        stats = replay_log(engine, path, max_scans=max_scans)
        profiler.disable()
        per_function = pstats.Stats(profiler).stats
        kernels_ms = {}
        for (_file, _line, name), (_, _, total, _, _) in per_function.items():
            if name in ("match_particles", "log_likelihoods_all", "insert_rays"):
                kernels_ms[name] = 1e3 * total / max(stats.updates, 1)
        report[f"T{tile_size}"] = {
            "updates": stats.updates,
            "update_cpu_p50_ms": stats.percentile_ms("update", 50, cpu=True),
            "update_cpu_p99_ms": stats.percentile_ms("update", 99, cpu=True),
            "update_wall_p50_ms": stats.percentile_ms("update", 50),
            "update_wall_p99_ms": stats.percentile_ms("update", 99),
            "kernel_wall_ms_per_update": kernels_ms,
            "memory_bytes": engine.maps.memory_bytes(),
        }
    return report


def filter_accuracy(methods: list[str], seeds: list[int]) -> dict:
    """Full Intel replay through the engine per matcher and seed: relations error and time.

    The engine's default configuration with tiles of 32 cells; only ``matcher.method`` changes.
    """
    from slamcore.engine.build import build_engine
    from slamcore.engine.config import EngineConfig
    from slamcore.engine.replay import replay_log
    from slamcore.eval.relations import score_relations

    path = dataset_file("intel/intel-910-rawodom.clf")
    relations = dataset_file("intel/intel.relations")
    if path is None or relations is None:
        return {}
    report = {}
    for method in methods:
        config = EngineConfig()
        config = config.model_copy(
            update={
                "map": config.map.model_copy(update={"tile_size": 32}),
                # model_copy does not validate: "correlative" is not in the config's Literal yet
                "matcher": config.matcher.model_copy(update={"method": method}),
            }
        )
        replay_log(build_engine(config, seed=0), path, max_scans=15)  # compile
        for seed in seeds:
            engine = build_engine(config, seed=seed)
            wall, cpu = time.perf_counter(), time.process_time()
            stats = replay_log(engine, path)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            result = score_relations(engine.trajectory(), relations)
            report[f"{method}/seed{seed}"] = {
                "trans_mean_m": result.trans_mean,
                "trans_std_m": result.trans_std,
                "rot_mean_deg": result.rot_mean_deg,
                "relations": result.n_matched,
                "wall_s": wall,
                "cpu_s": cpu,
                "update_cpu_p50_ms": stats.percentile_ms("update", 50, cpu=True),
                "update_cpu_p99_ms": stats.percentile_ms("update", 99, cpu=True),
            }
            print(method, seed, report[f"{method}/seed{seed}"], flush=True)
    return report


def warm_up() -> None:
    """Compile every kernel once so that timings exclude JIT."""
    maps = TiledMapSet(2)
    angles = np.linspace(-1.5, 1.5, 30)
    maps.insert_scans(np.zeros((2, 3)), np.full(30, 2.0, np.float32), angles, 0, 30, 5)
    points = np.column_stack((2 * np.cos(angles), 2 * np.sin(angles)))
    for kw in METHODS.values():
        ScanMatcher(**kw).match_all(maps, np.zeros((2, 3)), points)
    ScanMatcher().log_likelihood(maps, 0, np.zeros((3, 3)), points)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=150)
    parser.add_argument("--json", default=None)
    parser.add_argument("--engine", action="store_true", help="only the engine share (Intel)")
    parser.add_argument("--filter", action="store_true", help="only full Intel replays")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument(
        "--methods", nargs="+", default=["gauss_newton", "correlative", "hill_climb"]
    )
    args = parser.parse_args()
    if args.engine:
        print(json.dumps(engine_share(), indent=2))
        return
    if args.filter:
        print(json.dumps(filter_accuracy(args.methods, args.seeds), indent=2))
        return
    t0 = time.perf_counter()
    warm_up()
    results = {"jit_s": time.perf_counter() - t0}
    sim = simulated_scans(args.scans)
    results["sim_accuracy"] = accuracy(sim, warmup=10)
    for tile_size in (16, 32, 64):
        results[f"sim_speed_T{tile_size}"] = speed(sim, tile_size)
    results["tracking_methods"] = tracking_speed(sim)
    intel = intel_scans(args.scans)
    if intel is not None:
        results["intel_accuracy"] = accuracy(intel, warmup=10)
    text = json.dumps(results, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as out:
            out.write(text)


if __name__ == "__main__":
    main()
