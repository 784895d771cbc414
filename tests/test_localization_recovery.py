"""Issue 14: global starts from many candidates, kidnap detection on beams through walls, the
local fix of a drifted filter and prediction only where unmapped objects hide the map."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from slamcore.engine import build_localizer
from slamcore.engine._localization_kernels import (
    kept_through_wall_fractions,
    short_beams,
    through_wall_beams,
)
from slamcore.engine.localization import LocalizationConfig, distance_field
from slamcore.engine.protocol import feed
from slamcore.geometry import inverse, transform_points
from slamcore.grid import OccupancyGrid
from slamcore.sim import LIDAR_PRESETS, Simulator, TravelMeter, make_world
from slamcore.types import Pose2D
from tests.localization_fixtures import walled_room

NO_SLIP = {"fusion": {"slip": {"enabled": False}}}


def _room(half_size=4.0, resolution=0.1) -> OccupancyGrid:
    return walled_room(half_size, resolution)


def test_through_wall_beams_counts_only_rays_that_cross_a_mapped_wall():
    distance = distance_field(_room(), 2.0)
    pose = np.array([4.05, 4.05, 0.0])  # the room's centre; its walls 4.05 m away
    # on the wall, short of it, 0.2 m beyond its face (within the margin), 2 m beyond it
    points = np.array([[3.95, 0.0], [1.0, 0.0], [4.2, 0.0], [6.0, 0.0], [0.0, -6.0]])
    assert through_wall_beams(pose, np.zeros(2), points, distance, 0.1, 0.3) == 2
    assert through_wall_beams(pose, np.zeros(2), points[:3], distance, 0.1, 0.3) == 0
    # the ray starts at the sensor: from 4.5 m behind the base (outside the room) a beam to
    # 3.5 m behind it crosses the left wall
    behind = np.array([[-3.5, 0.0]])
    assert through_wall_beams(pose, np.zeros(2), behind, distance, 0.1, 0.3) == 0
    assert through_wall_beams(pose, np.array([-4.5, 0.0]), behind, distance, 0.1, 0.3) == 1


def test_kept_through_wall_fractions_match_one_pose_at_a_time():
    distance = distance_field(_room(), 2.0)
    rng = np.random.default_rng(4)
    poses = np.column_stack((rng.uniform(1.0, 7.0, (20, 2)), rng.uniform(-np.pi, np.pi, 20)))
    angles = rng.uniform(-np.pi, np.pi, 40)
    points = rng.uniform(0.3, 9.0, 40)[:, None] * np.column_stack((np.cos(angles), np.sin(angles)))
    sensor = np.array([0.1, 0.0])
    out = np.empty(20)
    kept_through_wall_fractions(poses, sensor, points, distance, 0.1, 0.3, 0.3, out)
    short = np.empty(40, dtype=np.bool_)
    for pose, fraction in zip(poses, out, strict=True):
        short_beams(pose, sensor, points, distance, 0.1, 0.3, short)
        kept = np.ascontiguousarray(points[~short])
        through = through_wall_beams(pose, sensor, kept, distance, 0.1, 0.3)
        assert fraction == (through / kept.shape[0] if kept.shape[0] else 0.0)
    assert out.max() > 0.0 and out.min() < out.max()  # the draw has both kinds


def test_a_global_start_weighs_many_candidates_then_keeps_at_most_max_particles():
    world = make_world("office", seed=0)
    grid = world.to_occupancy_grid()
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=1)
    config = LocalizationConfig(global_candidates=20_000, max_particles=3000, **NO_SLIP)
    localizer = build_localizer(grid, config, sim.laser_spec, 0)
    assert localizer.poses.shape[0] == 20_000 and not localizer.position_initialized
    counts = [e.diagnostics["n_particles"] for e in _scans(localizer, sim, 3)]
    assert max(counts) <= 3000
    few = build_localizer(grid, LocalizationConfig(global_candidates=0), sim.laser_spec, 0)
    assert few.poses.shape[0] == LocalizationConfig().global_particles


def test_global_localization_in_a_generated_office_finds_the_truth_not_a_look_alike():
    base = make_world("gen:office:0", seed=0)
    # a start in the middle of the route: offices of the same plan on both sides
    world = dataclasses.replace(base, route=base.route[6:], start_heading=None)
    grid = base.to_occupancy_grid()
    errors = {}
    for name, overrides in {"default": {}, "5000 uniform": {"global_candidates": 0}}.items():
        sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=3)
        localizer = build_localizer(grid, LocalizationConfig(**NO_SLIP, **overrides),
                                    sim.laser_spec, 4)  # fmt: skip
        errors[name] = _errors_after(localizer, sim, 6.0)
    # measured (simulator seed 3): 0.05 m at 6 m; from 5,000 uniform poses (global_candidates
    # 0) the cloud settled on a look-alike office 7.0 m away
    assert errors["default"][-1] < 0.2 and max(errors["default"][-20:]) < 0.2


def test_a_kidnap_that_keeps_the_score_up_is_caught_by_the_beams_through_walls():
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=5)
    # the score rule off: only the beams through walls can tell the filter it is lost
    config = LocalizationConfig(relocalize_after=0, recovery_alpha_fast=0.0, **NO_SLIP)
    localizer = build_localizer(world.to_occupancy_grid(), config, sim.laser_spec, 3,
                                initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
    events = sim.stream()
    before = [e.diagnostics.get("through_wall") for e in _scans(localizer, events, 150)]
    assert max(v for v in before[20:] if v is not None) < 0.25
    truth = localizer._pose_at_update
    target = next(p for p in localizer.free_space.sample(500, np.random.default_rng(0))
                  if np.hypot(*(p[:2] - truth[:2])) >= 10.0)  # fmt: skip
    shift = target[:2] - truth[:2]
    localizer.poses[:, :2] += shift
    localizer._pose_at_update = truth + np.array([*shift, 0.0])
    localizer._pose = localizer._pose_at_update.copy()
    after = _errors_after(localizer, events, 6.0)
    assert after[0] >= 9.0
    assert localizer.n_relocalizations >= 1
    assert after[-1] < 0.2


def test_relocalization_keeps_the_current_cloud_among_the_candidates():
    world = make_world("office", seed=0)
    grid = world.to_occupancy_grid()
    config = LocalizationConfig(global_candidates=1000, global_particles=800, relocalize_keep=0.5)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=1)
    localizer = build_localizer(grid, config, sim.laser_spec, 0,
                                initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
    old = localizer.poses.copy()
    localizer._relocalize()
    poses = localizer.poses
    kept = int(0.5 * config.global_particles)
    assert poses.shape[0] == 1000 + kept
    assert not localizer.position_initialized and localizer.n_relocalizations == 1
    # the kept ones: the old cloud spread by the initial pose's sigmas; the candidates: all over
    centre = old[:, :2].mean(axis=0)
    near = np.hypot(*(poses[1000:, :2] - centre).T)
    assert np.median(near) < 1.5 * config.initial_sigma_xy + 0.2 and near.max() < 5.0
    assert np.median(np.hypot(*(poses[:1000, :2] - centre).T)) > 5.0


def test_the_local_fix_sets_a_drifted_cloud_right_and_refuses_a_kidnapped_one():
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=5)
    start = Pose2D(*world.start_pose())
    localizer = build_localizer(world.to_occupancy_grid(), LocalizationConfig(**NO_SLIP),
                                sim.laser_spec, 3, initial_pose=start)  # fmt: skip
    last = _scans(localizer, sim, 150)[-1]
    truth = np.array([last.x, last.y, last.theta])  # tracking: within a few cm of the truth
    points = transform_points(inverse(truth), localizer.last_scan_world())
    tracked = localizer.poses.copy()
    # a drift as clutter makes it: 0.36 m and 5 degrees off
    localizer.poses = tracked + np.array([0.3, -0.2, 0.09])
    fixed = localizer._local_fix(points, 25.0)
    assert fixed is not None
    assert np.hypot(*(fixed[:2] - truth[:2])) < 0.1 and abs(fixed[2] - truth[2]) < 0.035
    # a kidnapping: the cloud 10 m or more away; nothing nearby explains the scan
    target = next(p for p in localizer.free_space.sample(500, np.random.default_rng(0))
                  if np.hypot(*(p[:2] - truth[:2])) >= 10.0)  # fmt: skip
    localizer.poses = tracked + np.array([*(target[:2] - truth[:2]), 0.0])
    assert localizer._local_fix(points, 25.0) is None


def test_an_update_whose_beams_all_end_short_of_the_map_only_predicts():
    laser = Simulator(make_world("office", seed=0), lidar=LIDAR_PRESETS["tim781"]).laser_spec
    localizer = build_localizer(_room(), LocalizationConfig(**NO_SLIP), laser, 0,
                                initial_pose=Pose2D(4.05, 4.05, 0.0))  # fmt: skip
    angles = np.linspace(-np.pi, np.pi, 60, endpoint=False)
    ring = np.column_stack((np.cos(angles), np.sin(angles)))
    pose = np.array([4.05, 4.05, 0.0])
    # the walls 4 m away all round; beds and people 1 m away hide them
    kept, n_short, hidden = localizer._mapped_beams(pose, 1.0 * ring)
    assert hidden and n_short == 60 and kept.shape[0] == 0
    on_walls = ring / np.abs(ring).max(axis=1, keepdims=True) * 3.95
    kept, n_short, hidden = localizer._mapped_beams(pose, on_walls)
    assert not hidden and n_short == 0 and kept.shape[0] == 60
    # a quarter of the walls seen is enough to weigh by
    mixed = np.where(np.arange(60)[:, None] < 15, on_walls, 1.0 * ring)
    assert not localizer._mapped_beams(pose, mixed)[2]
    assert localizer._mapped_beams(pose, mixed[1:])[2]


# --- helpers ---------------------------------------------------------------------------------


def _scans(localizer, sim_or_events, count: int) -> list:
    events = sim_or_events.stream() if isinstance(sim_or_events, Simulator) else sim_or_events
    out = []
    for event in events:
        estimate = feed(localizer, event.message)
        if event.kind == "scan":
            out.append(estimate)
            if len(out) >= count:
                break
    return out


def _errors_after(localizer, sim_or_events, metres: float) -> list[float]:
    """Position error (m) of every scan until the robot drove ``metres``."""
    events = sim_or_events.stream() if isinstance(sim_or_events, Simulator) else sim_or_events
    errors, travel = [], TravelMeter()
    for event in events:
        estimate = feed(localizer, event.message)
        if event.kind != "scan":
            continue
        truth = event.true_pose
        driven = travel.add(truth)
        errors.append(math.hypot(estimate.x - truth.x, estimate.y - truth.y))
        if driven >= metres:
            break
    return errors
