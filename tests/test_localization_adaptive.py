"""Issue 14: KLD-sampling, augmented MCL recovery, beam rejection, the localization score."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slamcore.engine import build_localizer
from slamcore.engine._localization_kernels import (
    beam_skip_log_weights,
    hit_fraction,
    kld_draw,
    kld_limit,
    likelihood_field_log_weights,
    refine_pose,
    short_beams,
)
from slamcore.engine.adaptive_mcl import KldSampler, LikelihoodAverages, localization_score
from slamcore.engine.localization import LocalizationConfig, distance_field
from slamcore.engine.protocol import feed
from slamcore.grid import OccupancyGrid
from slamcore.sim import (
    LIDAR_PRESETS,
    ROUTE_CLEARANCE_M,
    Simulator,
    TravelMeter,
    add_clutter,
    make_world,
)
from slamcore.types import Pose2D
from tests.localization_fixtures import walled_room

# --- KLD-sampling ----------------------------------------------------------------------------


def _reference_kld_limit(bins, err, z):
    if bins <= 1:
        return 1
    k = bins - 1
    return math.ceil(k / (2 * err) * (1 - 2 / (9 * k) + math.sqrt(2 / (9 * k)) * z) ** 3)


@pytest.mark.parametrize("bins", [0, 1, 2, 5, 40, 700])
def test_kld_limit_is_fox_2003_equation_9(bins):
    assert kld_limit(bins, 0.01, 0.99) == _reference_kld_limit(bins, 0.01, 0.99)
    assert kld_limit(bins, 0.05, 3.0) == _reference_kld_limit(bins, 0.05, 3.0)


def _reference_kld_draw(cumulative, uniforms, poses, bin_xy, bin_theta, err, z, lo, hi):
    seen, parents = set(), []
    for u in uniforms[:hi]:
        index = min(int(np.searchsorted(cumulative, u, side="right")), len(cumulative) - 1)
        parents.append(index)
        key = (math.floor(poses[index, 0] / bin_xy), math.floor(poses[index, 1] / bin_xy),
               math.floor(poses[index, 2] / bin_theta))  # fmt: skip
        seen.add(key)
        if len(parents) >= lo and len(parents) >= _reference_kld_limit(len(seen), err, z):
            break
    return parents


def test_kld_draw_matches_a_slow_reference():
    rng = np.random.default_rng(11)
    poses = np.column_stack((rng.normal(0, 2.0, 400), rng.normal(0, 1.0, 400),
                             rng.uniform(-np.pi, np.pi, 400)))  # fmt: skip
    weights = rng.random(400)
    cumulative = np.cumsum(weights) / weights.sum()
    uniforms = rng.random(3000)
    parents = np.empty(3000, dtype=np.int64)
    args = (0.5, 0.1745, 0.01, 0.99, 50, 3000)
    count = kld_draw(cumulative, uniforms, poses, *args, parents)
    expected = _reference_kld_draw(cumulative, uniforms, poses, *args)
    assert parents[:count].tolist() == expected


def test_kld_sampling_keeps_the_bounds_and_grows_with_the_spread():
    sampler = KldSampler(100, 5000, 0.01, 0.99, 0.5, 0.1745)
    rng = np.random.default_rng(2)
    tight = np.column_stack((rng.normal(3.25, 0.01, 1000), rng.normal(3.25, 0.01, 1000),
                             rng.normal(0.3, 0.01, 1000)))  # fmt: skip
    wide = np.column_stack((rng.uniform(0, 50, 1000), rng.uniform(0, 50, 1000),
                            rng.uniform(-np.pi, np.pi, 1000)))  # fmt: skip
    medium = tight + np.column_stack((rng.normal(0, 0.3, (1000, 2)), np.zeros(1000)))
    uniform = np.full(1000, 1e-3)
    n_tight = sampler.draw(tight, uniform, rng).size
    n_medium = sampler.draw(medium, uniform, rng).size
    n_wide = sampler.draw(wide, uniform, rng).size
    assert n_tight == 100  # one or a few bins: the minimum
    assert n_wide == 5000  # a bin per particle: the maximum
    assert 100 < n_medium < 5000


def test_one_particle_weighted_alone_gives_min_particles_copies_of_it():
    sampler = KldSampler(7, 50, 0.01, 0.99, 0.5, 0.1745)
    poses = np.random.default_rng(0).uniform(0, 20, (30, 3))
    weights = np.zeros(30)
    weights[4] = 1.0
    parents = sampler.draw(poses, weights, np.random.default_rng(1))
    assert parents.tolist() == [4] * 7


def test_particle_memory_follows_the_live_count():
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=4)
    config = LocalizationConfig(particles=2000, fusion={"slip": {"enabled": False}})
    localizer = build_localizer(world.to_occupancy_grid(), config, sim.laser_spec, 0,
                                initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
    assert localizer.poses.shape[0] == 2000
    counts = _drive(localizer, sim, 300)[:, 2]
    # measured: 2000 at the start, 100 to 300 once the cloud is tight (about 30 updates)
    assert counts[-1] < 600
    assert localizer.poses.nbytes == counts[-1] * 3 * 8
    assert localizer.log_weights.shape == (int(counts[-1]),)


# --- augmented MCL ---------------------------------------------------------------------------


def test_likelihood_averages_inject_nothing_while_the_likelihood_holds():
    averages = LikelihoodAverages(0.001, 0.1, 0.5)
    fractions = [averages.update(0.8) for _ in range(100)]
    assert max(fractions) == 0.0


def test_likelihood_averages_inject_when_the_likelihood_drops_capped():
    averages = LikelihoodAverages(0.001, 0.1, 0.5)
    for _ in range(50):
        averages.update(0.8)
    fractions = [averages.update(0.1) for _ in range(30)]
    assert 0.0 < fractions[0] < fractions[5] and max(fractions) == 0.5
    off = LikelihoodAverages(0.0, 0.0, 0.5)
    assert off.update(0.8) == 0.0 and off.update(0.01) == 0.0 and not off.enabled


def test_a_kidnapped_robot_scores_low_within_a_second_then_relocalizes_without_help():
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=5)
    config = LocalizationConfig(fusion={"slip": {"enabled": False}})
    localizer = build_localizer(world.to_occupancy_grid(), config, sim.laser_spec, 3,
                                initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
    events = sim.stream()
    before = _drive(localizer, events, 150)
    assert before[-1, 1] < 0.15 and before[-1, 3] > 0.8
    # carry the belief 10 m or more away, unannounced: the same as kidnapping the robot
    truth = before[-1, 4:6]
    target = next(p for p in localizer.free_space.sample(500, np.random.default_rng(0))
                  if np.hypot(*(p[:2] - truth)) >= 10.0)  # fmt: skip
    shift = target[:2] - localizer._pose_at_update[:2]
    localizer.poses[:, :2] += shift
    localizer._pose_at_update = localizer._pose_at_update + np.array([*shift, 0.0])
    localizer._pose = localizer._pose_at_update.copy()
    after = _drive(localizer, events, 600)
    stamps = after[:, 6] - after[0, 6]
    assert after[0, 1] >= 9.0
    assert after[stamps <= 1.0, 3].min() < 0.5  # the score falls within 1 s
    assert localizer.n_relocalizations >= 1 or after[:, 7].sum() > 0  # recovery did something
    # measured (seed 5): relocalized after 1.6 m, error below 0.2 m for good after 5.1 m
    assert after[-1, 1] < 0.2 and after[-50:, 3].min() > 0.5


# --- the localization score and the beam rejection -------------------------------------------


def test_localization_score_is_hits_times_a_spread_factor_in_unit_range():
    assert localization_score(1.0, 0.0, 0.5) == 1.0
    assert localization_score(0.8, 0.0, 0.5) == pytest.approx(0.8)
    assert localization_score(1.0, 0.5, 0.5) == pytest.approx(math.exp(-0.5))
    assert localization_score(1.0, 30.0, 0.5) < 1e-6
    assert localization_score(0.0, 0.0, 0.5) == 0.0


def _room(half_size=4.0, resolution=0.1) -> OccupancyGrid:
    return walled_room(half_size, resolution)


def test_hit_fraction_and_short_beams_in_a_room():
    grid = _room()
    distance = distance_field(grid, 2.0)
    pose = np.array([4.05, 4.05, 0.0])  # the room's centre, in the grid frame
    points = np.array([[3.95, 0.0], [0.0, 3.95], [1.0, 0.0], [-2.0, 0.5]])  # 2 walls, 2 short
    assert hit_fraction(pose, points, distance, 0.1, 0.15, 2.0) == 0.5
    assert hit_fraction(pose, points[:0], distance, 0.1, 0.15, 2.0) == 0.0
    short = np.empty(4, dtype=np.bool_)
    assert short_beams(pose, np.zeros(2), points, distance, 0.1, 0.3, short) == 2
    assert short.tolist() == [False, False, True, True]


def test_refine_pose_fits_a_room_scan_back_onto_the_walls():
    grid = _room(resolution=0.05)
    distance = distance_field(grid, 2.0)
    # end points on the four walls (the room's inner faces at 0.05 and 8.05 m), seen from the
    # true pose (4.0, 3.0, 0.1) in the grid frame
    angles = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    true = np.array([4.0, 3.0, 0.1])
    directions = np.column_stack((np.cos(angles + true[2]), np.sin(angles + true[2])))
    with np.errstate(divide="ignore"):
        tx = np.where(directions[:, 0] > 0, (8.05 - true[0]) / directions[:, 0],
                      (0.05 - true[0]) / directions[:, 0])  # fmt: skip
        ty = np.where(directions[:, 1] > 0, (8.05 - true[1]) / directions[:, 1],
                      (0.05 - true[1]) / directions[:, 1])  # fmt: skip
    ranges = np.minimum(np.abs(tx), np.abs(ty))
    points = np.column_stack((ranges * np.cos(angles), ranges * np.sin(angles)))
    fitted = np.empty(3)
    start = true + np.array([0.04, -0.03, 0.02])
    used = refine_pose(start, points, distance, 0.05, 2.0, 0.1, 10, fitted)
    assert used > 150
    np.testing.assert_allclose(fitted, true, atol=0.01)
    # no end point near a wall: the pose is kept
    assert refine_pose(start, points * 0.5, distance, 0.05, 2.0, 0.1, 10, fitted) == 0
    np.testing.assert_array_equal(fitted, start)


def _reference_beam_skip(poses, points, distance, resolution, sigma, z_hit, z_rand, far,
                         skip_distance, skip_threshold, error_threshold):  # fmt: skip
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    x = poses[:, :1] + c * points[:, 0] - s * points[:, 1]
    y = poses[:, 1:2] + s * points[:, 0] + c * points[:, 1]
    cols, rows = np.floor(x / resolution).astype(int), np.floor(y / resolution).astype(int)
    inside = (cols >= 0) & (cols < distance.shape[1]) & (rows >= 0) & (rows < distance.shape[0])
    d = np.full(x.shape, far)
    d[inside] = distance[rows[inside], cols[inside]]
    use = (d < skip_distance).sum(axis=0) >= skip_threshold * poses.shape[0]
    if (~use).sum() > error_threshold * points.shape[0]:
        use[:] = True
    density = z_hit * np.exp(-0.5 * (d / sigma) ** 2) / (np.sqrt(2 * np.pi) * sigma) + z_rand
    return (np.log(density) * use).sum(axis=1), int((~use).sum())


@pytest.mark.parametrize("error_threshold", [0.9, 0.0])
def test_beam_skip_kernel_matches_numpy_reference(error_threshold):
    rng = np.random.default_rng(8)
    distance = rng.uniform(0.0, 2.0, (40, 50)).astype(np.float32)
    poses = np.column_stack((rng.uniform(0.5, 3.0, 32), rng.uniform(0.5, 2.5, 32),
                             rng.uniform(-0.2, 0.2, 32)))  # fmt: skip
    points = rng.uniform(-1.0, 1.0, (25, 2))
    args = (distance, 0.05, 0.2, 0.95, 0.002, 2.0, 0.5, 0.3, error_threshold)
    out = np.empty(32)
    skipped = beam_skip_log_weights(poses, points, *args, out)
    expected, expected_skipped = _reference_beam_skip(poses, points, *args)
    np.testing.assert_allclose(out, expected, rtol=1e-9)
    assert skipped == expected_skipped
    if error_threshold == 0.0:  # no skipping allowed: the plain likelihood field
        plain = np.empty(32)
        likelihood_field_log_weights(poses, points, *args[:6], plain)
        np.testing.assert_allclose(out, plain, rtol=1e-9)


def test_clutter_keeps_the_route_clear_and_is_not_in_the_map():
    world = make_world("hospital", seed=0)
    cluttered = add_clutter(world, 120, seed=1)
    added = cluttered.occupied & ~world.occupied
    assert added.sum() > 120 * 50  # objects of 0.2 to 2 m^2 at 5 cm cells
    assert cluttered.path_clearance(cluttered.route) >= ROUTE_CLEARANCE_M
    assert (world.occupied == make_world("hospital", seed=0).occupied).all()
    again = add_clutter(world, 120, seed=1)
    assert (again.occupied == cluttered.occupied).all()
    with pytest.raises(ValueError, match="count"):
        add_clutter(world, -1, seed=0)


def test_tracking_holds_with_a_third_of_the_beams_on_unmapped_clutter():
    world = make_world("hospital", seed=0)
    sim = Simulator(add_clutter(world, 120, seed=1), lidar=LIDAR_PRESETS["tim781"], seed=1)
    grid = world.to_occupancy_grid()
    localizer = build_localizer(grid, LocalizationConfig(), sim.laser_spec, 0,
                                initial_pose=Pose2D(*world.start_pose()))  # fmt: skip
    rows = _drive(localizer, sim, 1500)
    settled = rows[100:, 1]
    # measured (1500 scans, 41 m): 31 % of the returns end off the map's walls; RMSE 0.119 m,
    # max 0.49 m here, 0.060 to 0.066 m / 0.22 to 0.24 m from a start 0.1 m off (simulator seeds
    # 1 to 4); without the short-reading rejection and the fit: 0.18 m / 0.58 m
    assert np.nanmean(rows[:, 8]) > 10  # of 60 beams per update, rejected as short readings
    assert np.sqrt(np.mean(settled**2)) < 0.15 and settled.max() < 0.6
    assert localizer.n_relocalizations == 0


# --- helpers ---------------------------------------------------------------------------------


def _drive(localizer, sim_or_events, max_scans: int) -> np.ndarray:
    """Rows of (driven m, error m, particles, score, true x, true y, stamp, injected, short
    beams (NaN between filter updates))."""
    events = sim_or_events.stream() if isinstance(sim_or_events, Simulator) else sim_or_events
    rows, travel = [], TravelMeter()
    for event in events:
        estimate = feed(localizer, event.message)
        if event.kind != "scan":
            continue
        truth = event.true_pose
        driven = travel.add(truth)
        d = estimate.diagnostics
        rows.append((driven, math.hypot(estimate.x - truth.x, estimate.y - truth.y),
                     d["n_particles"], d["localization_score"], truth.x, truth.y,
                     event.message.timestamp, d.get("injected", 0),
                     d.get("short_beams", math.nan)))  # fmt: skip
        if len(rows) >= max_scans:
            break
    return np.array(rows)
