"""Deferred filter updates: a scan that triggers an update is answered with its tracked pose,
the update runs before the next message, and the filter ends exactly where it would have."""

from __future__ import annotations

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.types import LaserScan
from tests.server_fixtures import drive_one_robot, running_server


def _engine_and_messages(seconds: float):
    simulator = Simulator(make_world("hospital", seed=0), lidar=LIDAR_PRESETS["tim781"], seed=3)
    config = EngineConfig().with_overrides({"filter": {"particles": 6}})
    messages = [event.message for event in simulator.stream(duration_s=seconds)]
    return (lambda: build_engine(config, simulator.laser_spec, 7)), messages


def _pose(estimate) -> tuple[float, float, float]:
    return (estimate.x, estimate.y, estimate.theta)


def test_deferred_updates_leave_the_filter_exactly_where_add_scan_does():
    make, messages = _engine_and_messages(14.0)
    direct, deferred = make(), make()
    pending_seen = 0
    for message in messages:
        expected = feed(direct, message)
        if not isinstance(message, LaserScan):
            feed(deferred, message)
            continue
        estimate, finish = deferred.add_scan_deferred(message)
        if finish is None:
            assert _pose(estimate) == _pose(expected) and estimate.updated == expected.updated
            continue
        pending_seen += 1
        # Answered before the update: the tracked pose, flagged, not the update's.
        assert expected.updated and not estimate.updated
        assert estimate.diagnostics["filter_update"] == "pending"
        assert "filter_update" not in expected.diagnostics
        updated = finish()
        assert updated.updated and _pose(updated) == _pose(expected)
    assert pending_seen >= 5
    np.testing.assert_array_equal(deferred.trajectory(), direct.trajectory())
    assert deferred.maps.version == direct.maps.version
    for particle in range(direct.maps.n_particles):
        np.testing.assert_array_equal(
            deferred.maps.dense_log_odds(particle), direct.maps.dense_log_odds(particle)
        )
    np.testing.assert_array_equal(deferred.particles()[0], direct.particles()[0])


def _drive_over_websocket(server, n_scans: int) -> tuple[list[dict], np.ndarray]:
    """One robot's replies over the ingest socket, in order, and its session's trajectory."""
    replies, session = drive_one_robot(server, n_scans)
    return replies, session.call(lambda engine: engine.trajectory()).result(60)


def test_a_real_server_answers_update_scans_at_once_and_ends_on_the_same_filter(tmp_path):
    n_scans = 60
    with running_server(
        tmp_path / "deferred", defer_filter_updates=True, background_filter_updates=False
    ) as server:
        deferred, deferred_trajectory = _drive_over_websocket(server, n_scans)
    with running_server(tmp_path / "direct", defer_filter_updates=False) as server:
        direct, direct_trajectory = _drive_over_websocket(server, n_scans)

    assert [r["type"] for r in deferred] == ["pose"] * n_scans == [r["type"] for r in direct]
    pending = [i for i, r in enumerate(deferred) if r["filter_update_pending"]]
    assert len(pending) >= 5 and not any(r["filter_update_pending"] for r in direct)
    for i, (early, waited) in enumerate(zip(deferred, direct, strict=True)):
        if i in pending:  # the tracked pose now; the other server waited for the update
            assert waited["updated"] and not early["updated"]
        else:  # every other pose, the ones right after an update included, is the same
            assert early["updated"] == waited["updated"], i
            assert (early["x"], early["y"], early["theta"]) == (
                waited["x"], waited["y"], waited["theta"],
            ), i  # fmt: skip
    np.testing.assert_array_equal(deferred_trajectory, direct_trajectory)
