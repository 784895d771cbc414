"""Benchmark of the fusion front-ends on simulated worlds with odometry faults.

For every scenario x seed the simulator's stream is recorded once and replayed into each
front-end mode (raw, ekf, heading_threshold, icp, icp_imu). Reported per mode:

- dead-reckoning ATE RMSE (m) of the front-end's pose at each scan time (SE(2)-aligned);
- with ``--engine``: ATE RMSE of the SLAM result (the engine with that fusion mode);
- the share of scans whose slip flag equals the simulator's slip truth (and recall);
- fusion cost per odometry/IMU message (us) and per scan (ms, ICP included);
- ICP p50/p99 (ms) for 1000-point scan pairs (``--icp-timing``);
- the time-alignment check: 40 ms clock offset + 20 % late messages vs in order (``--timing``).

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/fusion.py \\
        --world hospital --seeds 0 1 2 3 4 --duration 120 [--engine] [--icp-timing] [--timing]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.eval.ate import ate
from slamcore.fusion import FusionConfig, make_frontend
from slamcore.fusion.config import ExtrinsicsConfig, IcpConfig
from slamcore.fusion.icp import prepare_scan, register
from slamcore.geometry import between
from slamcore.sim import LIDAR_PRESETS, ImuNoise, OdometryNoise, Simulator, make_world
from slamcore.types import ImuSample, Odometry, Pose2D

SCENARIOS = {
    "clean": OdometryNoise(),
    "slip": OdometryNoise(slip_rate_per_min=6.0, slip_fraction=(0.3, 0.8)),
    "radius": OdometryNoise(wheel_radius_error=0.05),
    "drift": OdometryNoise(wheel_radius_mismatch=0.02, track_width_error=0.05),
}
MODES = ["raw", "ekf", "heading_threshold", "icp", "icp_imu"]


@dataclass
class Recording:
    events: list
    laser: object
    slip_events: list


def record(world_name: str, scenario: str, seed: int, duration: float | None) -> Recording:
    world = make_world(world_name, seed=0)
    sim = Simulator(world, odometry=SCENARIOS[scenario], imu=ImuNoise(), seed=seed)
    events = list(sim.stream(duration))
    return Recording(events, sim.laser_spec, list(sim.slip_events))


def feed_frontend(front, message) -> None:
    """Give odometry or IMU to a fusion front-end (scans go to ``observe_scan`` with the laser)."""
    if isinstance(message, Odometry):
        front.add_odometry(message)
    elif isinstance(message, ImuSample):
        front.add_imu(message)


MIN_SLIP_SPEED = 0.05  # m/s: a slipping wheel that does not turn leaves no trace


def _slipping(t: float, slip_events, speed: float) -> bool:
    """Slip truth at a scan: inside a slip event while the robot moves."""
    return speed > MIN_SLIP_SPEED and any(e.start <= t < e.end for e in slip_events)


def run_frontend(rec: Recording, mode: str) -> dict:
    front = make_frontend(FusionConfig(mode=mode), rec.laser)
    est, ref, flags, truth = [], [], [], []
    message_time = 0.0
    n_messages = 0
    scan_time = 0.0
    previous_truth = None
    for event in rec.events:
        msg = event.message
        if event.kind != "scan":
            t0 = time.perf_counter()
            feed_frontend(front, msg)
            message_time += time.perf_counter() - t0
            n_messages += 1
        else:
            t0 = time.perf_counter()
            front.observe_scan(msg, rec.laser)
            pose = front.pose_at(msg.timestamp)
            scan_time += time.perf_counter() - t0
            if pose is None:
                continue
            p = event.true_pose
            speed = 0.0
            if previous_truth is not None and msg.timestamp > previous_truth[0]:
                moved = math.hypot(p.x - previous_truth[1], p.y - previous_truth[2])
                speed = moved / (msg.timestamp - previous_truth[0])
            previous_truth = (msg.timestamp, p.x, p.y)
            est.append((msg.timestamp, pose.x, pose.y, pose.theta))
            ref.append((msg.timestamp, p.x, p.y, p.theta))
            flags.append(bool(front.diagnostics()["slip"]))
            truth.append(_slipping(msg.timestamp, rec.slip_events, speed))
    stats = ate(np.array(est), np.array(ref))
    flags_a, truth_a = np.array(flags), np.array(truth)
    return {
        "ate_rmse": stats.translation.rmse,
        "slip_correct_share": float(np.mean(flags_a == truth_a)),
        "slip_recall": float(flags_a[truth_a].mean()) if truth_a.any() else None,
        "slip_false_alarm": float(flags_a[~truth_a].mean()) if (~truth_a).any() else None,
        "us_per_message": 1e6 * message_time / max(n_messages, 1),
        "ms_per_scan": 1e3 * scan_time / max(len(est), 1),
        "weights_end": front.sensor_weights(),
    }


def run_engine(rec: Recording, mode: str, seed: int) -> dict:
    config = EngineConfig(fusion=FusionConfig(mode=mode))
    engine = build_engine(config, rec.laser, seed)
    ref = []
    started = time.perf_counter()
    for event in rec.events:
        feed(engine, event.message)
        if event.kind == "scan":
            p = event.true_pose
            ref.append((event.message.timestamp, p.x, p.y, p.theta))
    trajectory = engine.trajectory()
    stats = ate(trajectory, np.array(ref))
    return {"slam_ate_rmse": stats.translation.rmse, "slam_s": time.perf_counter() - started}


def icp_timing(n_pairs: int = 200) -> dict:
    """ICP p50/p99 (ms) on 1000-beam 360 deg scan pairs from the hospital world."""
    lidar = LIDAR_PRESETS["tim781"].with_(
        n_beams=1000, angle_min=-math.pi, angle_increment=2 * math.pi / 1000
    )
    sim = Simulator(make_world("hospital", seed=0), lidar=lidar, seed=0)
    scans = [(e.message, e.odom_pose) for e in sim.stream(60.0) if e.kind == "scan"]
    config = IcpConfig()
    prepared = [(prepare_scan(s, lidar.spec.mount, config), o) for s, o in scans]
    times, prep_times = [], []
    for (a, oa), (b, ob) in zip(prepared[:-1], prepared[1:], strict=True):
        guess = between(oa.as_array(), ob.as_array())
        t0 = time.perf_counter()
        register(b, a, guess, config)
        times.append(time.perf_counter() - t0)
        if len(times) >= n_pairs:
            break
    for s, _ in scans[:n_pairs]:
        t0 = time.perf_counter()
        prepare_scan(s, lidar.spec.mount, config)
        prep_times.append(time.perf_counter() - t0)
    times_ms = 1e3 * np.array(times)
    return {
        "pairs": len(times),
        "points": int(np.mean([p.points.shape[0] for p, _ in prepared])),
        "register_p50_ms": float(np.percentile(times_ms, 50)),
        "register_p99_ms": float(np.percentile(times_ms, 99)),
        "prepare_p99_ms": float(np.percentile(1e3 * np.array(prep_times), 99)),
    }


def timing_check(
    rec: Recording, mode: str = "ekf", seed: int = 0, icp_bias_gain: float | None = None
) -> dict:
    """ATE of the streamed scan poses with a 40 ms odometry clock offset and 20 % late messages
    against the in-order run (poses read at scan time, as the engine does)."""
    rng = np.random.default_rng(seed)
    reference = FusionConfig(mode=mode)
    if icp_bias_gain is not None:
        reference.ekf.icp_bias_gain = icp_bias_gain
    config = reference.model_copy(deep=True)
    config.time.odom_clock_offset_s = 0.04
    in_order = make_frontend(reference, rec.laser)
    shuffled = make_frontend(config, rec.laser)
    pending: list[tuple[float, object]] = []
    a, b = [], []

    for event in rec.events:
        msg = event.message
        if event.kind == "scan":
            due = [p for p in pending if p[0] <= msg.timestamp]
            for item in due:
                pending.remove(item)
                feed_frontend(shuffled, item[1])
            for front, out in ((in_order, a), (shuffled, b)):
                front.observe_scan(msg, rec.laser)
                pose = front.pose_at(msg.timestamp)
                if pose is not None:
                    out.append((msg.timestamp, pose.x, pose.y, pose.theta))
            continue
        feed_frontend(in_order, msg)
        shifted = msg
        if isinstance(msg, Odometry):
            shifted = Odometry(msg.timestamp - 0.04, msg.x, msg.y, msg.theta, msg.v, msg.omega)
        if rng.random() < 0.2:
            pending.append((msg.timestamp + rng.uniform(0.005, 0.05), shifted))
        else:
            feed_frontend(shuffled, shifted)
    n = min(len(a), len(b))
    stats = ate(np.array(b[:n]), np.array(a[:n]), align=False)
    diag = shuffled.diagnostics()["time"]
    return {
        "ate_vs_in_order_m": stats.translation.rmse,
        "max_m": stats.translation.max,
        "out_of_order": diag["out_of_order"],
        "rejected": diag["rejected"],
    }


def mount_check(world_name: str, seed: int, duration: float | None) -> dict:
    """Online laser-mount estimation: the laser really sits 5 cm further left and turned 3 deg
    from its nominal mount; the front-end is told the nominal mount."""
    nominal = LIDAR_PRESETS["tim781"]
    true_mount = Pose2D(nominal.mount.x, nominal.mount.y + 0.05, math.radians(3.0))
    lidar = nominal.with_(mount=true_mount)
    sim = Simulator(make_world(world_name, seed=0), lidar=lidar, seed=seed)
    config = FusionConfig(mode="ekf", extrinsics=ExtrinsicsConfig(online_estimation=True))
    front = make_frontend(config, nominal.spec)
    for event in sim.stream(duration):
        if event.kind != "scan":
            feed_frontend(front, event.message)
        else:
            front.observe_scan(event.message, nominal.spec)
            front.pose_at(event.message.timestamp)
    estimate = front.mount
    return {
        "true_mount": [true_mount.x, true_mount.y, math.degrees(true_mount.theta)],
        "estimate": [estimate.x, estimate.y, math.degrees(estimate.theta)],
        "yaw_error_deg": abs(math.degrees(estimate.theta - true_mount.theta)),
        "offset_error_m": math.hypot(estimate.x - true_mount.x, estimate.y - true_mount.y),
        "pairs": front.diagnostics().get("mount_pairs"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", default="hospital")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--duration", type=float, default=None, help="s of each run (route end)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--modes", nargs="+", default=MODES)
    parser.add_argument("--engine", action="store_true", help="also run SlamEngine per mode")
    parser.add_argument("--icp-timing", action="store_true")
    parser.add_argument("--timing", action="store_true", help="time-alignment check")
    parser.add_argument("--mount", action="store_true", help="online mount estimation check")
    parser.add_argument("--skip-runs", action="store_true", help="only the selected checks")
    parser.add_argument("--icp-bias-gain", type=float, default=None, help="for --timing only")
    parser.add_argument("--out", default=None, help="write all results as JSON here")
    args = parser.parse_args()

    # Warm the kernels up so that compilation does not enter the timings.
    warm = record(args.world, "clean", 0, 5.0)
    for mode in args.modes:
        run_frontend(warm, mode)

    results: dict = {"args": vars(args), "runs": []}
    if args.mount:
        results["mount_check"] = [mount_check(args.world, s, args.duration) for s in args.seeds]
        for row in results["mount_check"]:
            print("mount", json.dumps(row), flush=True)
    for scenario in [] if args.skip_runs else args.scenarios:
        for seed in args.seeds:
            rec = record(args.world, scenario, seed, args.duration)
            for mode in args.modes:
                row = {"scenario": scenario, "seed": seed, "mode": mode, **run_frontend(rec, mode)}
                if args.engine:
                    row.update(run_engine(rec, mode, seed))
                results["runs"].append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "weights_end"}), flush=True)
    summary = {}
    for scenario in [] if args.skip_runs else args.scenarios:
        for mode in args.modes:
            rows = [r for r in results["runs"] if r["scenario"] == scenario and r["mode"] == mode]
            keys = ["ate_rmse", "slip_correct_share", "us_per_message", "ms_per_scan"]
            if args.engine:
                keys.append("slam_ate_rmse")
            summary[f"{scenario}/{mode}"] = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    results["summary"] = summary
    if summary:
        print("\nscenario/mode  " + "  ".join(next(iter(summary.values())).keys()))
    for key, row in summary.items():
        print(f"{key:28s} " + "  ".join(f"{v:9.4f}" for v in row.values()))
    if args.icp_timing:
        results["icp_timing"] = icp_timing()
        print("icp", json.dumps(results["icp_timing"]))
    if args.timing:
        rec = record(args.world, "clean", args.seeds[0], args.duration)
        results["timing_check"] = timing_check(rec, icp_bias_gain=args.icp_bias_gain)
        print("timing", json.dumps(results["timing_check"]))
    if args.out:
        with open(args.out, "w") as handle:
            json.dump(results, handle, indent=1, default=str)


if __name__ == "__main__":
    main()
