"""The server's small parts on their own: the ingest queue, map tiles, safe paths."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from server.sessions.ingest_queue import CALL, IMU, ODOMETRY, SCAN, IngestQueue, Item, QueueClosed
from server.sessions.tiles import changed_tiles, decode_cells, encode_cells, encode_tiles
from server.settings import Settings
from server.storage.files import check_name, resolve_under


def test_full_queue_drops_the_oldest_scan_and_keeps_odometry():
    queue = IngestQueue(max_scans=2)
    for index in range(3):
        assert queue.put(Item(ODOMETRY, f"odom{index}")) == []
        dropped = queue.put(Item(SCAN, f"scan{index}"))
    assert [item.payload for item in dropped] == ["scan0"]
    order = []
    while (item := queue.get(timeout=0)) is not None:
        order.append(item.payload)
    assert order == ["odom0", "odom1", "scan1", "odom2", "scan2"]


def test_blocking_put_waits_for_room_instead_of_dropping():
    import threading

    queue = IngestQueue(max_scans=1)
    queue.put(Item(SCAN, "first"))
    result = {}

    def producer():
        result["dropped"] = queue.put(Item(SCAN, "second"), block=True, timeout=5)

    thread = threading.Thread(target=producer)
    thread.start()
    thread.join(0.2)
    assert thread.is_alive()  # waiting, not dropping
    assert queue.get(timeout=1).payload == "first"
    thread.join(5)
    assert result["dropped"] == [] and queue.get(timeout=1).payload == "second"


def test_closed_queue_refuses_input_and_returns_what_waited():
    queue = IngestQueue(max_scans=4)
    queue.put(Item(IMU, 1))
    queue.put(Item(CALL, 2))
    assert [item.payload for item in queue.close()] == [1, 2]
    with pytest.raises(QueueClosed):
        queue.put(Item(SCAN, 3))
    assert queue.get(timeout=0) is None


def _slow_changed_tiles(previous, current, tile):
    rows, cols = -(-current.shape[0] // tile), -(-current.shape[1] // tile)
    mask = np.zeros((rows, cols), dtype=bool)
    for r in range(rows):
        for c in range(cols):
            a = previous[r * tile : (r + 1) * tile, c * tile : (c + 1) * tile]
            b = current[r * tile : (r + 1) * tile, c * tile : (c + 1) * tile]
            mask[r, c] = not np.array_equal(a, b)
    return mask


@pytest.mark.parametrize("shape", [(1, 1), (64, 64), (100, 37), (130, 200)])
def test_changed_tiles_matches_a_cell_by_cell_reference(shape):
    rng = np.random.default_rng(3)
    previous = rng.integers(-1, 101, size=shape).astype(np.int8)
    current = previous.copy()
    flips = rng.integers(0, previous.size, size=5)
    current.flat[flips] = (current.flat[flips] + 7) % 100
    for tile in (8, 32, 64):
        np.testing.assert_array_equal(
            changed_tiles(previous, current, tile), _slow_changed_tiles(previous, current, tile)
        )


def test_encoded_tiles_rebuild_the_map_exactly():
    rng = np.random.default_rng(5)
    cells = rng.integers(-1, 101, size=(70, 130)).astype(np.int8)
    assert np.array_equal(decode_cells(encode_cells(cells), 70, 130), cells)
    mask = np.ones((2, 3), dtype=bool)
    canvas = np.zeros_like(cells)
    for tile in encode_tiles(cells, mask, 64):
        block = decode_cells(tile["data"], tile["height"], tile["width"])
        canvas[
            tile["row"] : tile["row"] + tile["height"], tile["col"] : tile["col"] + tile["width"]
        ] = block
    np.testing.assert_array_equal(canvas, cells)


def test_paths_cannot_leave_the_logs_folder(tmp_path):
    (tmp_path / "intel").mkdir()
    (tmp_path / "intel" / "a.log").write_text("x")
    (tmp_path.parent / "secret.log").write_text("x")
    (tmp_path / "link.log").symlink_to(tmp_path.parent / "secret.log")
    assert resolve_under(tmp_path, "intel/a.log") == (tmp_path / "intel" / "a.log").resolve()
    for bad in ("../secret.log", "/etc/passwd", "intel/../../secret.log", "link.log", "",
                ".git/config", "a\x00b", "intel\\..\\x"):  # fmt: skip
        with pytest.raises(ValueError):
            resolve_under(tmp_path, bad)


def test_map_names_are_plain_file_names():
    assert check_name("ward-3.v2") == "ward-3.v2"
    for bad in ("../x", "a/b", ".hidden", "a..b", "", "x" * 65, "naïve"):
        with pytest.raises(ValueError):
            check_name(bad)


def test_a_session_survives_an_engine_that_raises():
    from server.sessions import engine_io
    from server.sessions.publisher import Rates
    from server.sessions.session import Session
    from slamcore.engine.build import build_engine
    from slamcore.types import LaserSpec, Odometry
    from tests.server_fixtures import ANGLE_INCREMENT, ANGLE_MIN, N_BEAMS, simulated_drive

    class FaultyEngine:
        """The real engine, made to fail on one scan and on every map export."""

        def __init__(self, engine) -> None:
            self._engine = engine

        def __getattr__(self, name):
            return getattr(self._engine, name)

        def add_scan(self, scan):
            if abs(scan.timestamp - 100.3) < 1e-9:
                raise RuntimeError("engine bug on this scan")
            return self._engine.add_scan(scan)

        def occupancy_grid(self):
            raise RuntimeError("export bug")

    laser = LaserSpec(N_BEAMS, ANGLE_MIN, ANGLE_INCREMENT, 0.0, 30.0)
    config = engine_io.build_config({"filter": {"particles": 3}})
    engine = FaultyEngine(build_engine(config, laser))
    session = Session("s1", "r1", "mapping", engine, laser, {}, 8, Rates())
    session.watch(+1)  # so that the worker exports (and fails to export) the map
    session.start()
    try:
        futures = []
        for kind, body in simulated_drive(6):
            if kind == "odometry":
                session.submit(Odometry.create(**body))
            else:
                futures.append(session.submit_scan(body))
        outcomes = []
        for future in futures:
            try:
                outcomes.append(future.result(timeout=300) is not None)
            except RuntimeError:
                outcomes.append("raised")
        assert outcomes == [True, True, "raised", True, True, True]
        stats = session.stats()
        assert stats["scans_processed"] == 5 and stats["engine_errors"] >= 2
        assert session.alive and session.last_error is not None
    finally:
        session.stop()


@pytest.mark.parametrize(
    "tokens",
    [
        {"operator_tokens": [""]},
        {"viewer_tokens": ["   "]},
        {"operator_tokens": ["good", " padded "]},
        {"robot_tokens": {"cart-1": ""}},
        {"robot_tokens": {"  ": "secret"}},
    ],
)
def test_blank_or_padded_tokens_are_refused_by_the_settings(tokens):
    with pytest.raises(ValidationError, match="tokens"):
        Settings(**tokens)


def test_blank_tokens_from_the_environment_are_refused(monkeypatch):
    monkeypatch.setenv("SLAM_ROBOT_TOKENS", '{"cart-1": " "}')
    with pytest.raises(ValidationError, match="blank"):
        Settings()
