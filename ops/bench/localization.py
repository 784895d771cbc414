"""Monte Carlo localization in simulated worlds: tracking, clutter, global starts, kidnapping, time.

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/localization.py \
        [--cases tracking tracking_no_slip clutter global kidnap] [--seed 1] [--starts 20] \
        [--kidnaps 30] [--world-seeds 20 21 22] [--max-scans N] [--clutter 120] \
        [--config '{"fusion": {"icp": {"source_points": 500}}}']

The simulator drives a world's route (calibrated-robot odometry error, TiM781 LiDAR, 811
beams); the localizer gets odometry, IMU and scans as a robot would send them, on the world's
true map (``World.to_occupancy_grid()``). Cases:

- ``tracking``: the hospital, default :class:`LocalizationConfig`, initial pose 0.3 m and 10
  degrees off; ``tracking_no_slip``: the same without the front-end's ICP slip check;
- ``clutter``: the same, the simulator's world with ``--clutter`` unmapped objects
  (:func:`slamcore.sim.add_clutter`) beside the route, the map without them; the fraction of
  beams that end more than 0.15 m from a mapped wall at the true pose is reported;
- ``global``: ``--starts`` random starts on the route of each of ``gen:office``,
  ``gen:hospital_wing`` and ``gen:ring`` (world seeds ``--world-seeds``; 0-19 were for tuning),
  no initial pose; success = every scan from 5 to 6 m of travel within 0.2 m and 5 degrees;
- ``kidnap``: ``--kidnaps`` trials on the routes of ``--kidnap-worlds`` (default the hospital;
  ``gen:KIND:SEED`` works): track from the true start, and after
  ``KIDNAP_AFTER_M`` the particle cloud is moved as a whole to a random free pose at least
  10 m away (the same as carrying the robot away unannounced); success = every scan from 5 to
  6 m of travel after it within 0.2 m and 5 degrees; also the time (scan stamps) until the
  localization score is below 0.5.

Prints markdown tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import numpy as np

from slamcore.engine.build import build_localizer
from slamcore.engine.localization import LocalizationConfig, distance_field
from slamcore.engine.protocol import feed
from slamcore.geometry import compose, transform_points, wrap_angles
from slamcore.sim import LIDAR_PRESETS, Simulator, TravelMeter, add_clutter, make_world
from slamcore.types import Pose2D

CONVERGED_M = 0.3
SETTLE_M = 2.0
SUCCESS_M, SUCCESS_DEG = 0.2, 5.0
WINDOW_M = (5.0, 6.0)
"""Travel (m) over which every scan must be within the success tolerance."""
KIDNAP_AFTER_M = 3.0
KIDNAP_MIN_M = 10.0
GLOBAL_KINDS = ("office", "hospital_wing", "ring")


def _heading_error(a: float, b: float) -> float:
    return (a - b + math.pi) % (2 * math.pi) - math.pi


def _unexplained(grid, distance, event, laser) -> float:
    """Fraction of the scan's returns ending > 0.15 m from a mapped wall at the true pose."""
    scan = event.message
    ranges = scan.ranges
    angles = scan.angle_min + np.arange(ranges.size) * scan.angle_increment
    ok = np.isfinite(ranges) & (ranges < scan.range_max)
    if not ok.any():
        return 0.0
    points = np.column_stack((ranges[ok] * np.cos(angles[ok]), ranges[ok] * np.sin(angles[ok])))
    mount = laser.mount.as_array()
    truth = event.true_pose.as_array()
    world = transform_points(compose(truth, mount), points)
    cols, rows = grid.world_to_cell(world[:, 0], world[:, 1])
    inside = (cols >= 0) & (cols < grid.width) & (rows >= 0) & (rows < grid.height)
    d = np.full(world.shape[0], 2.0)
    d[inside] = distance[rows[inside], cols[inside]]
    return float(np.mean(d > 0.15))


def tracking(case: str, seed: int, max_scans: int | None, clutter: int, overrides=None) -> dict:
    """One drive of the hospital route from an offset initial pose."""
    world = make_world("hospital", seed=0)
    sim_world = add_clutter(world, clutter, seed) if case == "clutter" else world
    sim = Simulator(sim_world, lidar=LIDAR_PRESETS["tim781"], seed=seed)
    config = LocalizationConfig(**(overrides or {}))
    if case == "tracking_no_slip":
        config.fusion.slip.enabled = False
    x, y, theta = world.start_pose()
    initial = Pose2D(x + 0.3 * math.cos(1.0), y + 0.3 * math.sin(1.0), theta + 0.1745)
    grid = world.to_occupancy_grid()
    localizer = build_localizer(grid, config, sim.laser_spec, seed, initial_pose=initial)
    distance = distance_field(grid, 2.0) if case == "clutter" else None
    rows, times, update_times, scores, counts, unexplained = [], [], [], [], [], []
    cpu_times = []
    travel = TravelMeter()
    for event in sim.stream():
        tick, cpu_tick = time.perf_counter(), time.thread_time()
        estimate = feed(localizer, event.message)
        elapsed = time.perf_counter() - tick
        if event.kind != "scan":
            continue
        times.append(elapsed)
        cpu_times.append(time.thread_time() - cpu_tick)
        if estimate.updated:
            update_times.append(elapsed)
        truth = event.true_pose
        driven = travel.add(truth)
        error = math.hypot(estimate.x - truth.x, estimate.y - truth.y)
        rows.append((driven, error, _heading_error(estimate.theta, truth.theta)))
        scores.append(estimate.diagnostics["localization_score"])
        counts.append(estimate.diagnostics["n_particles"])
        if distance is not None and len(rows) % 10 == 0:
            unexplained.append(_unexplained(grid, distance, event, sim.laser_spec))
        if max_scans is not None and len(rows) >= max_scans:
            break
    out = _summary(np.array(rows), np.array(times), np.array(update_times))
    scores, counts = np.array(scores), np.array(counts)
    return out | {
        "case": case,
        "seed": seed,
        "score_above_0.8": float(np.mean(scores > 0.8)),
        "cpu_p99_ms": float(np.percentile(cpu_times, 99) * 1e3),
        "score_p5": float(np.percentile(scores, 5)),
        "particles_mean": float(counts.mean()),
        "particles_max": int(counts.max()),
        "unexplained": float(np.mean(unexplained)) if unexplained else 0.0,
        "relocalizations": localizer.n_relocalizations,
        "local_fixes": localizer.n_local_fixes,
    }


def _summary(rows: np.ndarray, times: np.ndarray, update_times: np.ndarray) -> dict:
    lost = np.flatnonzero(rows[:, 1] >= CONVERGED_M)
    if lost.size == 0:
        converged_m = 0.0
    elif lost[-1] + 1 < rows.shape[0]:
        converged_m = float(rows[lost[-1] + 1, 0])
    else:
        converged_m = math.inf
    scored = rows[rows[:, 0] >= converged_m + SETTLE_M]
    after_start = rows[rows[:, 0] >= SETTLE_M]
    out = {
        "rmse_all_m": float(np.sqrt(np.mean(after_start[:, 1] ** 2))),
        "max_all_m": float(after_start[:, 1].max()),
        "scans": int(rows.shape[0]),
        "driven_m": float(rows[-1, 0]),
        "converged_after_m": converged_m,
        "rmse_m": math.nan,
        "max_m": math.nan,
        "heading_rmse_deg": math.nan,
        "scan_p50_ms": float(np.percentile(times, 50) * 1e3),
        "scan_p99_ms": float(np.percentile(times, 99) * 1e3),
        "update_p99_ms": float(np.percentile(update_times, 99) * 1e3),
    }
    if scored.size:
        out["rmse_m"] = float(np.sqrt(np.mean(scored[:, 1] ** 2)))
        out["max_m"] = float(scored[:, 1].max())
        out["heading_rmse_deg"] = float(np.degrees(np.sqrt(np.mean(scored[:, 2] ** 2))))
    return out


def _route_from(world, rng: np.random.Generator, need_m: float):
    """A copy of ``world`` whose route starts at a random point with ``need_m`` of route left."""
    route = world.route
    lengths = np.hypot(*np.diff(route, axis=0).T)
    total = float(lengths.sum())
    if total <= need_m:
        return world
    s = rng.uniform(0.0, total - need_m)
    ends = np.cumsum(lengths)
    i = int(np.searchsorted(ends, s, side="right"))
    f = (s - (ends[i] - lengths[i])) / lengths[i]
    start = route[i] + f * (route[i + 1] - route[i])
    new_route = np.vstack((start, route[i + 1 :]))
    return dataclasses.replace(world, route=new_route, start_heading=None)


def _within(rows: list, start_m: float) -> bool:
    """Every scan from ``start_m + WINDOW_M[0]`` to ``start_m + WINDOW_M[1]`` within tolerance
    (and the window reached)."""
    window = [r for r in rows if start_m + WINDOW_M[0] <= r[0] <= start_m + WINDOW_M[1]]
    return bool(window) and all(
        e <= SUCCESS_M and abs(h) <= math.radians(SUCCESS_DEG) for _, e, h in window
    )


def _drive(localizer, sim, until_m: float, on_scan=None) -> list:
    rows, travel = [], TravelMeter()
    for event in sim.stream():
        estimate = feed(localizer, event.message)
        if event.kind != "scan":
            continue
        truth = event.true_pose
        driven = travel.add(truth)
        error = math.hypot(estimate.x - truth.x, estimate.y - truth.y)
        rows.append((driven, error, _heading_error(estimate.theta, truth.theta)))
        if on_scan is not None:
            on_scan(driven, event, estimate)
        if driven >= until_m:
            break
    return rows


def global_starts(kind: str, world_seed: int, starts: int, seed: int) -> dict:
    """Global localization from ``starts`` random points of a generated world's route."""
    base = make_world(f"gen:{kind}:{world_seed}", seed=0)
    grid = base.to_occupancy_grid()
    rng = np.random.default_rng([seed, world_seed])
    successes, converged_at = 0, []
    for trial in range(starts):
        world = _route_from(base, rng, WINDOW_M[1] + 1.0)
        sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=seed * 1000 + trial)
        localizer = build_localizer(grid, LocalizationConfig(), sim.laser_spec, seed + trial)
        rows = _drive(localizer, sim, WINDOW_M[1])
        successes += _within(rows, 0.0)
        bad = [r[0] for r in rows if r[1] > SUCCESS_M]
        converged_at.append(bad[-1] if bad else 0.0)
    return {
        "world": f"gen:{kind}:{world_seed}",
        "starts": starts,
        "success": successes / starts,
        "converged_median_m": float(np.median(converged_at)),
    }


def kidnaps(trials: int, seed: int, world_name: str = "hospital") -> dict:
    """Kidnapping trials on a world's route (see the module docstring)."""
    base = make_world(world_name, seed=0)
    grid = base.to_occupancy_grid()
    rng = np.random.default_rng([seed, 0x1D])
    successes, score_delays = 0, []
    for trial in range(trials):
        world = _route_from(base, rng, KIDNAP_AFTER_M + WINDOW_M[1] + 1.0)
        sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=seed * 1000 + trial)
        localizer = build_localizer(grid, LocalizationConfig(), sim.laser_spec, seed + trial,
                                    initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
        state = {"at": None, "stamp": None, "delay": math.inf}

        def on_scan(driven, event, estimate, state=state, localizer=localizer):
            if state["at"] is None and driven >= KIDNAP_AFTER_M:
                _teleport_cloud(localizer, event.true_pose, rng)
                state["at"], state["stamp"] = driven, event.message.timestamp
            elif state["at"] is not None and math.isinf(state["delay"]):
                if estimate.diagnostics["localization_score"] < 0.5:
                    state["delay"] = event.message.timestamp - state["stamp"]

        rows = _drive(localizer, sim, KIDNAP_AFTER_M + WINDOW_M[1], on_scan)
        successes += state["at"] is not None and _within(rows, state["at"])
        score_delays.append(state["delay"])
    delays = np.array(score_delays)
    return {
        "world": world_name,
        "trials": trials,
        "success": successes / trials,
        "score_below_0.5_within_1s": float(np.mean(delays <= 1.0)),
        "score_delay_median_s": float(np.median(delays)),
    }


def _teleport_cloud(localizer, truth: Pose2D, rng: np.random.Generator) -> None:
    """Move the whole particle cloud rigidly so that its mean sits on a random free pose at
    least ``KIDNAP_MIN_M`` from ``truth``: the belief is as wrong as after a kidnapping."""
    for _ in range(1000):
        target = localizer.free_space.sample(1, rng)[0]
        if math.hypot(target[0] - truth.x, target[1] - truth.y) >= KIDNAP_MIN_M:
            break
    current = localizer._pose_at_update
    c, s = math.cos(target[2] - current[2]), math.sin(target[2] - current[2])
    rel = localizer.poses[:, :2] - current[:2]
    moved = localizer.poses.copy()
    moved[:, 0] = target[0] + c * rel[:, 0] - s * rel[:, 1]
    moved[:, 1] = target[1] + s * rel[:, 0] + c * rel[:, 1]
    moved[:, 2] = wrap_angles(localizer.poses[:, 2] + (target[2] - current[2]))
    localizer.poses = np.ascontiguousarray(moved)
    localizer._pose_at_update = target.copy()
    localizer._pose = target.copy()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--cases",
        nargs="+",
        default=["tracking", "clutter", "global", "kidnap"],
        choices=["tracking", "tracking_no_slip", "clutter", "global", "kidnap"],
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--tracking-seeds",
        type=int,
        nargs="+",
        default=None,
        help="simulator seeds of the tracking cases (default: --seed)",
    )
    parser.add_argument("--max-scans", type=int, default=None)
    parser.add_argument("--clutter", type=int, default=120)
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--kidnaps", type=int, default=30)
    parser.add_argument("--world-seeds", type=int, nargs="+", default=[20])
    parser.add_argument("--kidnap-worlds", nargs="+", default=["hospital"])
    parser.add_argument("--config", default="{}", help="LocalizationConfig overrides (JSON), "
                        "tracking cases only")  # fmt: skip
    args = parser.parse_args()  # fmt: skip
    overrides = json.loads(args.config)
    tracked = [
        tracking(case, seed, args.max_scans, args.clutter, overrides)
        for case in args.cases
        if case in ("tracking", "tracking_no_slip", "clutter")
        for seed in (args.tracking_seeds or [args.seed])
    ]
    if tracked:
        print("| case | seed | scans | driven m | beams unexplained | RMSE / max m from 2 m "
              "| converged after m | RMSE / max m after | heading RMSE deg | score > 0.8 "
              "| score p5 | particles mean / max | scan p50 / p99 ms "
              "| update p99 ms | scan CPU p99 ms | relocalizations | local fixes |")  # fmt: skip
        print("| --- " * 17 + "|")
        for r in tracked:
            print(f"| {r['case']} | {r['seed']} | {r['scans']} | {r['driven_m']:.0f} "
                  f"| {r['unexplained']:.2f} | {r['rmse_all_m']:.3f} / {r['max_all_m']:.3f} "
                  f"| {r['converged_after_m']:.1f} | {r['rmse_m']:.3f} / {r['max_m']:.3f} "
                  f"| {r['heading_rmse_deg']:.2f} | {r['score_above_0.8']:.2f} "
                  f"| {r['score_p5']:.2f} | {r['particles_mean']:.0f} / {r['particles_max']} "
                  f"| {r['scan_p50_ms']:.2f} / {r['scan_p99_ms']:.2f} "
                  f"| {r['update_p99_ms']:.2f} | {r['cpu_p99_ms']:.2f} "
                  f"| {r['relocalizations']} | {r['local_fixes']} |", flush=True)  # fmt: skip
    if "global" in args.cases:
        print("\n| world | starts | success (0.2 m, 5 deg at 5-6 m) | converged after (median) m |")
        print("| --- | --- | --- | --- |")
        for world_seed in args.world_seeds:
            for kind in GLOBAL_KINDS:
                r = global_starts(kind, world_seed, args.starts, args.seed)
                print(f"| {r['world']} | {r['starts']} | {r['success']:.2f} "
                      f"| {r['converged_median_m']:.1f} |", flush=True)  # fmt: skip
    if "kidnap" in args.cases:
        print("\n| world | trials | recovered (0.2 m, 5 deg at 5-6 m after) "
              "| score < 0.5 within 1 s | median time to score < 0.5 s |")  # fmt: skip
        print("| --- | --- | --- | --- | --- |")
        for world_name in args.kidnap_worlds:
            r = kidnaps(args.kidnaps, args.seed, world_name)
            print(f"| {r['world']} | {r['trials']} | {r['success']:.2f} "
                  f"| {r['score_below_0.5_within_1s']:.2f} "
                  f"| {r['score_delay_median_s']:.2f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
