"""Simulated drives for the loop-closure tests: true poses, drifted poses and base-frame scans.

The drift is ours (seeded): each true increment between nodes is scaled, bent by a heading
bias per metre and perturbed, then chained, as a front end that drifts slowly would report.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from slamcore.geometry import between, compose, transform_points
from slamcore.sim import LIDAR_PRESETS, Simulator, World
from slamcore.sim.floorplan import FloorPlan

# a light version of the TiM781 (271 beams, 1 deg apart, 2 Hz) keeps the tests fast
LIDAR = dataclasses.replace(
    LIDAR_PRESETS["tim781"],
    rate_hz=2.0,
    n_beams=271,
    angle_increment=LIDAR_PRESETS["tim781"].angle_increment * 3,
)


@dataclass(frozen=True)
class Drive:
    timestamps: np.ndarray  # (n,) s
    true_poses: np.ndarray  # (n, 3)
    drifted_poses: np.ndarray  # (n, 3)
    points: list[np.ndarray]  # base frame, (m, 2) each


def drive(
    world: World,
    duration_s: float,
    spacing_m: float = 0.8,
    scale_error: float = 0.01,
    heading_bias_per_m: float = 0.0008,
    seed: int = 0,
    repeat: bool = False,
) -> Drive:
    """Nodes every ``spacing_m`` (or 0.3 rad) of true motion, with drifted odometry poses."""
    sim = Simulator(world, lidar=LIDAR, seed=seed, repeat=repeat)
    mount = np.array([LIDAR.mount.x, LIDAR.mount.y, LIDAR.mount.theta])
    true, points, stamps = [], [], []
    for event in sim.stream(duration_s=duration_s):
        if event.kind != "scan":
            continue
        pose = event.true_pose.as_array()
        if true:
            moved = np.hypot(*(pose[:2] - true[-1][:2]))
            if moved < spacing_m and abs(pose[2] - true[-1][2]) < 0.3:
                continue
        true.append(pose)
        points.append(transform_points(mount, event.message.points()))
        stamps.append(event.message.timestamp)
    true_poses = np.array(true)
    rng = np.random.default_rng(seed + 1)
    drifted = [true_poses[0]]
    for step in between(true_poses[:-1], true_poses[1:]):
        distance = np.hypot(step[0], step[1])
        noisy = step * np.array([1.0 + scale_error, 1.0 + scale_error, 1.0])
        noisy[2] += heading_bias_per_m * distance
        noisy += rng.normal(0.0, [0.01, 0.01, 0.002])
        drifted.append(compose(drifted[-1], noisy))
    return Drive(np.array(stamps), true_poses, np.array(drifted), points)


def feed(closer, run: Drive) -> np.ndarray:
    """Feed a drive to a loop closer as the engine would; returns the engine-frame transform.

    After each applied correction the engine's later poses are in the corrected frame (it
    moved its particles by the correction), so the drifted poses are moved by it too.
    """
    frame = np.zeros(3)
    for k in range(run.true_poses.shape[0]):
        closer.add_node(run.timestamps[k], compose(frame, run.drifted_poses[k]), run.points[k])
        if closer.optimization_due:
            correction = closer.optimize()
            closer.apply(correction)
            frame = compose(correction.transform, frame)
    return frame


def door_corridor(length: float = 50.0, period: float = 7.0, resolution: float = 0.025) -> World:
    """A straight 2.5 m corridor with a door recess on both sides every ``period`` metres.

    The route drives to the far end and back, so the way back sees the same doors again.
    """
    width = 2.5
    plan = FloorPlan(length + 4.0, width + 4.0, resolution, (-2.0, -2.0))
    plan.outline(0.0, 0.0, length, width, 0.5)  # thicker than the 0.3 m recesses
    for x in np.arange(period / 2.0, length - 1.0, period):
        plan.box(x, -0.3, x + 1.0, 0.0, value=False)
        plan.box(x, width, x + 1.0, width + 0.3, value=False)
    c = width / 2.0
    route = np.array([(1.5, c), (length - 1.5, c), (1.5, c)])
    return World("door_corridor", plan.occupied, resolution, plan.origin, route)
