"""The session backend seam: settings, and the Ray actor's body driven directly (no Ray).

``EngineActor`` is the code each Ray actor runs; here it runs in this process, so that its
answers can be compared with a local engine's on the same input, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from server.sessions import engine_io
from server.sessions.engine_actor import CALLABLE, EngineActor, EngineSpec
from server.settings import Settings
from slamcore.types import LaserScan, Odometry
from tests.server_fixtures import simulated_drive

N_SCANS = 12


def _messages() -> list[Odometry | LaserScan]:
    messages = []
    for kind, body in simulated_drive(N_SCANS):
        if kind == "odometry":
            messages.append(Odometry.create(body["timestamp"], body["x"], body["y"], body["theta"]))
        else:
            ranges = np.asarray(body["ranges"], dtype=np.float32)
            n = ranges.size
            messages.append(
                LaserScan.create(body["timestamp"], ranges, -np.pi / 2, np.pi / (n - 1), 0.0, 30.0)
            )
    return messages


def _spec() -> EngineSpec:
    return EngineSpec("mapping", engine_io.build_config({"filter": {"particles": 5}}), None, 3)


def test_backend_ray_without_an_address_is_refused_naming_ray_address():
    with pytest.raises(ValidationError, match="ray_address"):
        Settings(backend="ray")
    assert Settings(backend="ray", ray_address="127.0.0.1:6379").backend == "ray"
    assert Settings().backend == "inprocess"


def test_the_actor_body_answers_as_a_local_engine_with_odometry_sent_with_each_scan():
    local = _spec().build()
    actor = EngineActor(_spec(), warm=False)
    backlog: list = []
    for message in _messages():
        if isinstance(message, Odometry):
            local.add_odometry(message)
            backlog.append(("add_odometry", (message,)))
            continue
        expected = local.add_scan(message)
        (got, pending), version = actor.add_scan_deferred(backlog, message)
        backlog = []
        if pending:
            got, version = actor.finish_update()
        assert (got.x, got.y, got.theta) == (expected.x, expected.y, expected.theta)
        assert version == local.map_version
    assert actor.attribute("add_scan") == (CALLABLE, local.map_version)
    assert actor.attribute("tile_size")[0] == local.tile_size
    snapshot, _ = actor.export_map(1)
    np.testing.assert_array_equal(snapshot.cells, engine_io.export_map(local, 1).cells)


def test_an_actor_started_from_a_checkpoint_goes_on_exactly_as_the_engine_it_saved(tmp_path):
    messages = _messages()
    half = len(messages) // 2
    first = EngineActor(_spec(), warm=False)
    first.run([("add_odometry", (m,)) if isinstance(m, Odometry) else ("add_scan", (m,))
               for m in messages[:half]], "", ())  # fmt: skip
    path = tmp_path / "nested" / "engine.npz"
    first.save_checkpoint(str(path))
    second = EngineActor(_spec(), checkpoint=str(path), warm=False)
    for message in messages[half:]:
        name = "add_odometry" if isinstance(message, Odometry) else "add_scan"
        a, _ = first.run([], name, (message,))
        b, _ = second.run([], name, (message,))
        if a is not None:
            assert (a.x, a.y, a.theta) == (b.x, b.y, b.theta)
    assert first.attribute("map_version") == second.attribute("map_version")


def test_a_missing_engine_attribute_raises_attribute_error_as_a_local_engine_would():
    actor = EngineActor(_spec(), warm=False)
    with pytest.raises(AttributeError):
        actor.attribute("no_such_thing")
