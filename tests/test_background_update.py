"""Filter updates in a thread of their own: the next scans are tracked while the update runs,
the filter ends bit for bit where ``add_scan`` leaves it, and only the tracked poses differ."""

from __future__ import annotations

import os
import threading

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.engine.tilemap import TiledMapSet
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.types import LaserScan
from tests.server_fixtures import (
    drive_one_robot,
    running_server,
)

TRACKED_WHILE_RUNNING = 2  # scans the tests track while each update is held


def _engines_and_messages(seconds: float):
    simulator = Simulator(make_world("hospital", seed=0), lidar=LIDAR_PRESETS["tim781"], seed=3)
    config = EngineConfig().with_overrides({"filter": {"particles": 6}})
    messages = [event.message for event in simulator.stream(duration_s=seconds)]
    direct = build_engine(config, simulator.laser_spec, 7)
    background = build_engine(config, simulator.laser_spec, 7)
    assert background.set_background_updates(True)
    return direct, background, messages


def _hold_updates(engine) -> threading.Semaphore:
    """Each background update waits for one release before it runs (the real update then)."""
    gate = threading.Semaphore(0)
    real = engine._filter_step

    def held(*args):
        gate.acquire(timeout=30)
        return real(*args)

    engine._filter_step = held
    return gate


def test_a_snapshot_is_one_particle_frozen():
    rng = np.random.default_rng(0)
    angles = np.linspace(-1.5, 1.5, 60)
    maps = TiledMapSet(3, resolution=0.05, tile_size=16)
    poses = rng.uniform(-1, 1, (3, 3))
    maps.insert_scans(poses, rng.uniform(0.5, 4.0, 60).astype(np.float32), angles, 0.1, 10, 0)
    before = maps.dense_log_odds(1)
    snapshot = maps.snapshot(1)
    assert snapshot.n_particles == 1 and snapshot.origin == maps.origin
    np.testing.assert_array_equal(snapshot.dense_log_odds(0), before)
    # Later writes, also to tiles the snapshot copied and beyond its extent, do not reach it.
    for _ in range(5):
        ranges = rng.uniform(0.5, 9.0, 60).astype(np.float32)
        maps.insert_scans(poses + rng.normal(0, 0.2, (3, 3)), ranges, angles, 0.1, 10, 0)
    assert not np.array_equal(maps.dense_log_odds(1)[: before.shape[0], : before.shape[1]], before)
    np.testing.assert_array_equal(snapshot.dense_log_odds(0), before)


def test_background_updates_keep_the_filter_and_move_only_the_tracked_poses():
    direct, background, messages = _engines_and_messages(14.0)
    gate = _hold_updates(background)
    states, updates, since = [], [], None
    for message in messages:
        expected = feed(direct, message)
        if not isinstance(message, LaserScan):
            feed(background, message)
            continue
        estimate, finish = background.add_scan_deferred(message)
        assert finish is None  # the engine runs it
        state = estimate.diagnostics.get("filter_update")
        updates.append(expected.updated)
        if estimate.updated:  # the first scan starts the maps at once
            assert len(updates) == 1 and expected.updated
            continue
        states.append(state)
        assert (state == "pending") == expected.updated
        if state == "pending":
            since = 0
        elif since is not None:
            assert state == "running"  # the update is held: tracked beside it
            since += 1
            if since == TRACKED_WHILE_RUNNING:
                gate.release()
                background.wait_for_update()  # no update falls due while one runs (see below)
                since = None
    gate.release()
    assert states.count("pending") >= 5
    assert states.count("running") >= TRACKED_WHILE_RUNNING * states.count("pending") - 2
    # The filter is where add_scan leaves it, bit for bit.
    got, want = background.trajectory(), direct.trajectory()
    assert background.maps.version == direct.maps.version
    for particle in range(direct.maps.n_particles):
        np.testing.assert_array_equal(
            background.maps.dense_log_odds(particle), direct.maps.dense_log_odds(particle)
        )
    np.testing.assert_array_equal(background.particles()[0], direct.particles()[0])
    # Update scans sit at the update's pose; tracked scans near add_scan's (other map, start).
    np.testing.assert_array_equal(got[:, 0], want[:, 0])
    updated = np.asarray(updates)
    np.testing.assert_allclose(got[updated, 1:], want[updated, 1:], atol=1e-9)
    moved = np.hypot(*(got[:, 1:3] - want[:, 1:3]).T)
    assert moved.max() < 0.10 and np.count_nonzero(moved[~updated] > 1e-9) > 0


def test_an_update_due_while_one_runs_is_postponed_not_waited_for():
    _, engine, messages = _engines_and_messages(14.0)
    gate = _hold_updates(engine)
    stream = iter(messages)

    def next_scan_state() -> str | None:
        for message in stream:
            if isinstance(message, LaserScan):
                estimate, _ = engine.add_scan_deferred(message)
                return estimate.diagnostics.get("filter_update")
            feed(engine, message)
        raise AssertionError("the drive ended")

    states = [next_scan_state()]
    while states.count("postponed") < 3:  # held while the robot drives on
        states.append(next_scan_state())
    assert states.count("pending") == 1
    step = engine._flight.step
    gate.release()
    engine.wait_for_update()
    assert engine.step == step + 1
    # The next scan runs the postponed update.
    assert next_scan_state() == "pending"
    gate.release()
    engine.wait_for_update()
    assert engine.step == step + 2


def test_readers_do_not_wait_for_a_running_update_and_a_map_does():
    _, engine, messages = _engines_and_messages(6.0)
    gate = _hold_updates(engine)
    scans = 0
    for message in messages:
        if not isinstance(message, LaserScan):
            feed(engine, message)
            continue
        estimate, _ = engine.add_scan_deferred(message)
        scans += 1
        if estimate.diagnostics.get("filter_update") == "pending":
            break
    version = engine.map_version
    trajectory, (poses, weights) = engine.trajectory(), engine.particles()
    assert engine._flight is not None  # none of them waited for the held update
    assert trajectory.shape == (scans, 4) and poses.shape == (6, 3) and weights.shape == (6,)
    gate.release()
    engine.occupancy_grid()  # waits for the update and takes it in
    assert engine._flight is None and engine.map_version > version
    assert engine.trajectory().shape == (scans, 4)


def _drive(server, n_scans: int):
    """One robot's replies over the ingest socket, its trajectory and its particles."""
    replies, session = drive_one_robot(server, n_scans)
    settings = server.app.state.settings
    wanted = settings.defer_filter_updates and settings.background_filter_updates
    assert session.background_updates == wanted, session.background_updates
    session.call(lambda engine: engine.wait_for_update()).result(60)
    trajectory = session.call(lambda engine: engine.trajectory()).result(60)
    particles = session.call(lambda engine: engine.particles()[0]).result(60)
    return replies, trajectory, particles


def test_a_real_server_runs_updates_beside_the_next_scans(tmp_path):
    n_scans = 60
    with running_server(tmp_path / "bg", background_filter_updates=True) as server:
        replies, trajectory, particles = _drive(server, n_scans)
    with running_server(tmp_path / "direct", defer_filter_updates=False) as server:
        direct, direct_trajectory, direct_particles = _drive(server, n_scans)

    assert [r["type"] for r in replies] == ["pose"] * n_scans == [r["type"] for r in direct]
    assert [r["id"] for r in replies] == [r["id"] for r in direct]  # in order
    pending = [r["filter_update_pending"] for r in replies]
    updated = [r["updated"] for r in direct]
    assert replies[0]["updated"] and not any(r["updated"] for r in replies[1:])  # maps start
    states = [r["filter_update"] for r in replies]
    # How many updates run depends on the machine's speed (postponed ones merge); some do.
    assert "running" in states and sum(pending) >= 1
    # Until an update falls due while one runs (timing), the filter is add_scan's bit for bit.
    first = states.index("postponed") if "postponed" in states else n_scans
    assert pending[1:first] == updated[1:first]
    rows = np.asarray(updated) & (np.arange(n_scans) < first)
    np.testing.assert_allclose(trajectory[rows], direct_trajectory[rows], atol=1e-9)
    assert trajectory.shape == direct_trajectory.shape == (n_scans, 4)
    np.testing.assert_array_equal(trajectory[:, 0], direct_trajectory[:, 0])
    assert np.hypot(*(trajectory[:, 1:3] - direct_trajectory[:, 1:3]).T).max() < 0.25
    if first == n_scans:
        np.testing.assert_array_equal(particles, direct_particles)


def test_the_update_thread_runs_at_the_nice_it_was_given():
    _, engine, messages = _engines_and_messages(6.0)
    assert engine.set_background_updates(True, nice=7)
    seen = []
    real = engine._filter_step

    def observed(*args):  # runs in the update thread
        seen.append((threading.current_thread().name, os.getpriority(os.PRIO_PROCESS, 0)))
        return real(*args)

    engine._filter_step = observed
    for message in messages:
        if not isinstance(message, LaserScan):
            feed(engine, message)
            continue
        estimate, _ = engine.add_scan_deferred(message)
        if estimate.diagnostics.get("filter_update") == "pending":
            break
    engine.wait_for_update()
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert seen == [("slam-update", min(own + 7, 19))]
