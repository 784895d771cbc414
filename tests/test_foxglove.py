"""The Foxglove live view over a real socket: a plain ``foxglove.websocket.v1`` client subscribes
to a live session's grid and scan channels and decodes them (protobuf, by hand)."""

from __future__ import annotations

import json
import struct
import time

import numpy as np
import pytest
from websockets.sync.client import connect

from server.settings import Settings
from tests.server_fixtures import (
    ANGLE_MIN,
    FAST_CONFIG,
    LASER,
    N_BEAMS,
    free_port,
    running_server,
    simulated_drive,
)

# foxglove-sdk 0.30 serves the protocol as "foxglove.sdk.v1" (formerly "foxglove.websocket.v1").
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # binary opcode of a message on a subscription
# Field numbers of the foxglove protobuf schemas (foxglove/schemas, Grid.proto, LaserScan.proto).
GRID_COLUMN_COUNT, GRID_ROW_STRIDE, GRID_CELL_STRIDE, GRID_DATA = 4, 6, 7, 9
SCAN_START_ANGLE, SCAN_RANGES = 4, 6


def _varint(buffer: bytes, offset: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = buffer[offset]
        offset += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, offset


def protobuf_fields(buffer: bytes) -> dict[int, list]:
    """Field number -> raw values (int for varints, bytes for the rest) of one message."""
    fields: dict[int, list] = {}
    offset = 0
    while offset < len(buffer):
        key, offset = _varint(buffer, offset)
        number, wire_type = key >> 3, key & 7
        if wire_type == 0:
            value, offset = _varint(buffer, offset)
        elif wire_type == 1:
            value, offset = buffer[offset : offset + 8], offset + 8
        elif wire_type == 2:
            length, offset = _varint(buffer, offset)
            value, offset = buffer[offset : offset + length], offset + length
        elif wire_type == 5:
            value, offset = buffer[offset : offset + 4], offset + 4
        else:
            raise AssertionError(f"unexpected protobuf wire type {wire_type}")
        fields.setdefault(number, []).append(value)
    return fields


def _fixed32(value: bytes) -> int:
    return struct.unpack("<I", value)[0]


def decode_grid(payload: bytes) -> np.ndarray:
    """The int8 cells (rows, columns) of a ``foxglove.Grid`` with one int8 field."""
    fields = protobuf_fields(payload)
    columns = _fixed32(fields[GRID_COLUMN_COUNT][0])  # the schema's uint32 are fixed32
    assert _fixed32(fields[GRID_ROW_STRIDE][0]) == columns
    assert _fixed32(fields[GRID_CELL_STRIDE][0]) == 1
    data = np.frombuffer(fields[GRID_DATA][0], dtype=np.int8)
    return data.reshape(-1, columns)


def decode_scan(payload: bytes) -> tuple[float, np.ndarray]:
    """Start angle (rad) and ranges (m) of a ``foxglove.LaserScan``."""
    fields = protobuf_fields(payload)
    start_angle = struct.unpack("<d", fields[SCAN_START_ANGLE][0])[0]
    ranges = np.frombuffer(b"".join(fields[SCAN_RANGES]), dtype="<f8")
    return start_angle, ranges


class FoxgloveClient:
    """A plain WebSocket client speaking the Foxglove WebSocket protocol (v1)."""

    def __init__(self, url: str) -> None:
        self.socket = connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        assert self.socket.subprotocol == SUBPROTOCOL
        self.channels: dict[str, dict] = {}
        self.topics_by_subscription: dict[int, str] = {}

    def recv(self, timeout: float) -> tuple[str, bytes] | None:
        """Next message data as (topic, payload); control messages are handled, None returned."""
        try:
            frame = self.socket.recv(timeout=timeout)
        except TimeoutError:
            return None
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "advertise":
                for channel in message["channels"]:
                    self.channels[channel["topic"]] = channel
            return None
        assert frame[0] == MESSAGE_DATA
        subscription_id, _log_time = struct.unpack_from("<IQ", frame, 1)
        return self.topics_by_subscription[subscription_id], frame[13:]

    def wait_for_topics(self, topics: list[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not all(topic in self.channels for topic in topics):
            assert time.monotonic() < deadline, f"not advertised: {topics}, have {self.channels}"
            self.recv(timeout=max(0.1, deadline - time.monotonic()))

    def subscribe(self, topics: list[str]) -> None:
        subscriptions = []
        for topic in topics:
            subscription_id = len(self.topics_by_subscription) + 1
            self.topics_by_subscription[subscription_id] = topic
            channel = self.channels[topic]
            assert channel["encoding"] == "protobuf"
            subscriptions.append({"id": subscription_id, "channelId": channel["id"]})
        self.socket.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with running_server(tmp_path_factory.mktemp("foxglove"), foxglove_port=free_port()) as running:
        yield running


def test_a_foxglove_client_decodes_the_sessions_grid_and_scan(server):
    with server.client() as client:
        body = {"robot_id": "robot-fox", "laser": LASER, "config": FAST_CONFIG}
        response = client.post("/api/v1/sessions", json=body)
        assert response.status_code == 201, response.text
        session_id = response.json()["id"]
    viewer = FoxgloveClient(server.app.state.foxglove_url)
    topics = [f"/{session_id}/map", f"/{session_id}/scan"]
    viewer.wait_for_topics([*topics, f"/{session_id}/pose", f"/{session_id}/tf"], timeout=30)
    viewer.subscribe(topics)

    last_ranges = None
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        for index, (kind, message) in enumerate(simulated_drive(40)):
            robot.send(json.dumps({"type": kind, "id": index, **message}))
            if kind == "scan":
                last_ranges = np.asarray(message["ranges"])
                assert json.loads(robot.recv(timeout=60))["type"] == "pose"

    session = server.app.state.manager.get(session_id)
    grid = scan = None
    deadline = time.monotonic() + 30
    # Ingest has ended, so the newest grid and scan must come to equal the session's own.
    while time.monotonic() < deadline:
        received = viewer.recv(timeout=max(0.1, deadline - time.monotonic()))
        if received is not None:
            topic, payload = received
            if topic.endswith("/map"):
                grid = decode_grid(payload)
            else:
                scan = decode_scan(payload)
        if _matches(grid, scan, session.map_snapshot(), last_ranges):
            break
    viewer.socket.close()
    snapshot = session.map_snapshot()
    assert grid is not None and scan is not None and snapshot is not None
    assert grid.shape == (snapshot.height, snapshot.width)
    np.testing.assert_array_equal(grid, snapshot.cells)
    start_angle, ranges = scan
    assert ranges.size == N_BEAMS
    assert start_angle == pytest.approx(ANGLE_MIN)
    np.testing.assert_allclose(ranges, last_ranges, atol=1e-4)


def _matches(grid, scan, snapshot, last_ranges) -> bool:
    if grid is None or scan is None or snapshot is None:
        return False
    if grid.shape != snapshot.cells.shape or not np.array_equal(grid, snapshot.cells):
        return False
    return scan[1].shape == last_ranges.shape and np.allclose(scan[1], last_ranges, atol=1e-4)


def test_the_foxglove_view_is_refused_while_tokens_are_set(tmp_path):
    settings = Settings(data_dir=tmp_path, foxglove_port=free_port(), viewer_tokens=["v"])
    with pytest.raises(ValueError, match="Foxglove view"):
        settings.check_safe_to_bind()
