"""Generated worlds (slamcore.sim.generator), their routes, and exploration routes on ROS maps."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from slamcore.cli import app
from slamcore.grid.mapio import save_ros_map_data
from slamcore.planning._kernels import weighted_geodesic_distance
from slamcore.sim import ROUTE_CLEARANCE_M, ImuNoise, LidarModel, Simulator, make_world
from slamcore.sim._kernels import descend
from slamcore.sim.generator import GENERATED_KINDS, GeneratorOptions, generate_world
from slamcore.sim.layout import _dense
from slamcore.sim.scenario import ODOMETRY_PRESETS, Scenario

#: Small worlds keep the tests fast; the generator's defaults reach 120 m.
SMALL = GeneratorOptions(corridor_m=(20.0, 40.0), room_visits=2)
#: One beam, one scan a second: driving a route without paying for ray casting.
CHEAP_LIDAR = LidarModel("cheap", 1, 0.0, 0.01, 0.0, 10.0, 1.0)


def drive_poses(world) -> np.ndarray:
    """True (x, y, theta) at 10 Hz along the whole route."""
    sim = Simulator(world, lidar=CHEAP_LIDAR, odom_rate_hz=10.0, imu=ImuNoise(rate_hz=1.0))
    return np.array([e.true_pose.as_array() for e in sim.stream() if e.kind == "odom"])


@pytest.mark.parametrize("kind", GENERATED_KINDS)
def test_generated_world_is_the_same_for_a_seed_and_differs_between_seeds(kind):
    first, again = generate_world(kind, 3, SMALL), generate_world(kind, 3, SMALL)
    np.testing.assert_array_equal(first.occupied, again.occupied)
    np.testing.assert_array_equal(first.traversable, again.traversable)
    np.testing.assert_array_equal(first.route, again.route)
    other = generate_world(kind, 4, SMALL)
    assert other.occupied.shape != first.occupied.shape or (other.occupied != first.occupied).any()


def _centre_line_run(world) -> float:
    """Free length (m) of the corridor's centre line east of the west end wall."""
    x0, y = world.route[0]
    xs = np.arange(x0, world.extent[2], world.resolution)
    clear = world.clearance_at(np.column_stack((xs, np.full_like(xs, y)))) > 0.3
    blocked = np.flatnonzero(~clear)
    end = xs[blocked[0]] if blocked.size else xs[-1]
    return float(end)  # the west end wall is at x = 0


@pytest.mark.parametrize("seed", range(4))
def test_corridor_lengths_stay_within_the_asked_range(seed):
    options = GeneratorOptions(corridor_m=(30.0, 36.0))
    office = generate_world("office", seed, options)
    assert 30.0 - 0.3 <= _centre_line_run(office) <= 36.0 + 0.3
    wing = generate_world("hospital_wing", seed, options)
    # A wing may end in a day room (8 to 12 m) beyond its corridor.
    assert 30.0 - 0.3 <= _centre_line_run(wing) <= 36.0 + 12.0 + 0.3
    ring = generate_world("ring", seed, GeneratorOptions(corridor_m=(60.0, 70.0)))
    second_lap = np.hypot(*np.diff(ring.route[-6:], axis=0).T).sum()
    assert 60.0 - 1e-6 <= second_lap <= 70.0 + 1e-6


@pytest.mark.parametrize("kind", GENERATED_KINDS)
def test_generated_route_keeps_its_clearance_and_the_drive_never_touches_a_wall(kind):
    world = generate_world(kind, 11, SMALL)
    assert world.path_clearance(world.route) >= ROUTE_CLEARANCE_M
    assert np.hypot(*(world.route[-1] - world.route[0])) < 1e-9
    poses = drive_poses(world)
    assert world.clearance_at(poses[:, :2]).min() >= ROUTE_CLEARANCE_M - 0.05
    assert np.hypot(*(poses[-1, :2] - world.route[0])) < 0.05


@pytest.mark.parametrize("seed", [0, 5])
def test_ring_route_drives_the_ring_twice_and_closes_the_loop(seed):
    world = generate_world("ring", seed, SMALL)
    route = world.route
    start = route[0]
    assert np.hypot(*(route[-1] - start)) < 1e-9
    # Dense samples near the start, in separate visits at least 20 m of driving apart.
    samples = _dense(route, 0.1)
    travelled = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(samples, axis=0).T))))
    near = travelled[np.hypot(*(samples - start).T) < 0.3]
    visits = 1 + np.count_nonzero(np.diff(near) > 20.0)
    assert visits >= 3  # start, after the first lap, after the second (the overlap)
    # The second lap alone goes round the whole ring: it reaches all four sides.
    lap = route[-6:]
    assert np.ptp(lap[:, 0]) > 10.0 and np.ptp(lap[:, 1]) > 5.0


def test_hospital_wing_has_rooms_doors_and_a_route_that_enters_them():
    world = generate_world("hospital_wing", 1, GeneratorOptions(corridor_m=(50.0, 60.0)))
    y = world.route[0, 1]
    # The route leaves the corridor's centre line on both sides: into rooms north and south.
    assert world.route[:, 1].max() > y + 3.0 and world.route[:, 1].min() < y - 3.0
    # The corridor walls are broken by doors, not gone.
    xs = np.arange(2.0, 48.0, 0.05)
    width = 2.0 * y
    for wall_y in (-0.075, width + 0.075):
        cols, rows = world.world_to_cell(np.column_stack((xs, np.full_like(xs, wall_y))))
        assert 0.4 < world.occupied[rows, cols].mean() < 1.0


def test_generated_names_pick_kind_and_seed():
    world = make_world("gen:ring:7")
    assert world.name == "gen:ring:7"
    np.testing.assert_array_equal(world.occupied, generate_world("ring", 7).occupied)
    assert make_world("gen:atrium", seed=2).name == "gen:atrium:2"
    assert make_world("gen:random:3").name.split(":")[1] in GENERATED_KINDS
    with pytest.raises(ValueError, match="gen:KIND"):
        make_world("gen:castle:1")
    with pytest.raises(ValueError, match="not an integer"):
        make_world("gen:ring:x")


def test_generated_world_scans_see_its_walls():
    world = generate_world("hospital_wing", 2, SMALL)
    sim = Simulator(world, seed=0)
    scans = [e for e in sim.stream(duration_s=2.0) if e.kind == "scan"]
    assert len(scans) >= 20
    for event in scans:
        ranges = np.asarray(event.message.ranges, dtype=np.float64)
        finite = np.isfinite(ranges)
        assert finite.mean() > 0.9  # indoors nearly every beam hits a wall (a few drop out)
        assert np.median(ranges[finite]) < 10.0
    pose = scans[-1].true_pose.as_array()
    exact = sim.lidar.true_ranges(world, pose)
    assert np.isfinite(exact).mean() > 0.95


def test_scenario_brings_people_dropouts_and_the_odometry_preset_to_the_simulator():
    world = generate_world("atrium", 1, SMALL)
    sim = Scenario(world.name, seed=3, odometry="uncalibrated", people=3, dropout=0.2).simulator(
        world
    )
    assert len(sim.people) == 3
    assert sim.lidar.dropout_probability == 0.2
    assert sim.odometry == ODOMETRY_PRESETS["uncalibrated"] != ODOMETRY_PRESETS["calibrated"]
    scans = [e.message for e in sim.stream(duration_s=1.0) if e.kind == "scan"]
    dropped = np.mean([np.isnan(np.asarray(s.ranges)).mean() for s in scans])
    assert 0.1 < dropped < 0.3
    with pytest.raises(ValueError, match="odometry"):
        Scenario("gen:ring:1", odometry="bald tyres")


def _reference_weighted_distance(cost, start):
    """Plain Dijkstra with heapq over 8 neighbours: step length times the mean cell cost."""
    h, w = cost.shape
    dist = np.full((h, w), np.inf)
    dist[start] = 0.0
    heap = [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr or dc) and 0 <= rr < h and 0 <= cc < w and np.isfinite(cost[rr, cc]):
                    nd = d + math.hypot(dr, dc) * 0.5 * (cost[r, c] + cost[rr, cc])
                    if nd < dist[rr, cc]:
                        dist[rr, cc] = nd
                        heapq.heappush(heap, (nd, (rr, cc)))
    return dist


def test_unit_cost_geodesic_distance_matches_dijkstra_and_descent_reaches_the_start():
    rng = np.random.default_rng(3)
    passable = rng.random((25, 30)) > 0.25
    passable[2, 3] = True
    field = weighted_geodesic_distance(np.where(passable, 1.0, np.inf), 2, 3)
    np.testing.assert_allclose(
        field, _reference_weighted_distance(np.where(passable, 1.0, np.inf), (2, 3))
    )
    reachable = np.argwhere(np.isfinite(field))
    far = tuple(reachable[np.argmax(field[np.isfinite(field)])])
    path = descend(field, far[0], far[1])
    assert tuple(path[0]) == far and tuple(path[-1]) == (2, 3)
    assert np.all(passable[path[:, 0], path[:, 1]])
    assert np.all(np.abs(np.diff(path, axis=0)) <= 1)


def test_weighted_geodesic_distance_matches_a_plain_dijkstra():
    rng = np.random.default_rng(4)
    cost = rng.uniform(1.0, 4.0, size=(23, 31))
    cost[rng.random(cost.shape) < 0.25] = np.inf
    cost[5, 7] = 1.0
    expected = _reference_weighted_distance(cost, (5, 7))
    got = weighted_geodesic_distance(cost, 5, 7)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert np.isinf(weighted_geodesic_distance(cost, *np.argwhere(np.isinf(cost))[0])).all()


def test_exploration_route_on_a_wing_sized_ros_map_covers_its_rooms_and_corridor(tmp_path):
    world = generate_world(
        "hospital_wing", 1, GeneratorOptions(corridor_m=(60.0, 70.0)), resolution=0.05
    )
    yaml_path = tmp_path / "wing.yaml"
    save_ros_map_data(world.to_ros(), world.resolution, world.origin, yaml_path)
    loaded = make_world(str(yaml_path))
    np.testing.assert_array_equal(loaded.occupied, world.occupied)
    route = loaded.route
    assert loaded.path_clearance(route) >= ROUTE_CLEARANCE_M
    assert np.hypot(*(route[-1] - route[0])) < 1e-9
    # Most free space is within 2 m of the route: the rooms behind their doors too (a route
    # that cannot pass 1.2 m doors covers 66 % here).
    free_rows, free_cols = np.nonzero(~loaded.blocked())
    free = loaded.cell_centres(free_cols[::7], free_rows[::7])
    samples = _dense(route, 0.2)
    nearest = np.full(free.shape[0], np.inf)
    for chunk in np.array_split(samples, max(1, samples.shape[0] // 256)):
        d = np.hypot(free[:, None, 0] - chunk[None, :, 0], free[:, None, 1] - chunk[None, :, 1])
        nearest = np.minimum(nearest, d.min(axis=1))
    assert np.mean(nearest <= 2.0) >= 0.8
    # Both ends of the long corridor: the west end wall (x = 0) and the far east.
    corridor_y = world.route[0, 1]
    on_corridor = samples[np.abs(samples[:, 1] - corridor_y) < 1.0]
    assert on_corridor[:, 0].min() < 2.0
    assert samples[:, 0].max() > free[:, 0].max() - 3.0
    # Pure pursuit cuts corners, through doorways too, but keeps clear of the walls.
    poses = drive_poses(loaded)
    assert loaded.clearance_at(poses[:, :2]).min() >= ROUTE_CLEARANCE_M - 0.05


def test_slam_sim_drives_a_generated_world_and_names_its_files_without_colons(tmp_path):
    result = CliRunner().invoke(
        app, ["sim", "gen:ring:3", "--duration", "1", "--people", "2", "-o", str(tmp_path),
              "--no-png"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert (tmp_path / "gen_ring_3.clf").is_file()
    assert make_world(str(tmp_path / "gen_ring_3_map.yaml")).occupied.any()
