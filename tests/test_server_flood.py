"""A flooding robot beside a calm one: per-session rate limits drop and count the excess."""

from __future__ import annotations

import json
import re
import threading
import time

import pytest
from websockets.sync.client import connect

from server.sessions.rate_limit import TokenBucket
from tests.server_fixtures import FAST_CONFIG, LASER, running_server, simulated_drive

SCAN_RATE_HZ = 20.0
BURST_S = 1.0
CAPACITY = int(SCAN_RATE_HZ * BURST_S)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    limits = {"max_scan_rate_hz": SCAN_RATE_HZ, "rate_burst_s": BURST_S}
    with running_server(tmp_path_factory.mktemp("flood"), **limits) as running:
        yield running


def _create(server, robot_id: str) -> str:
    with server.client() as client:
        body = {"robot_id": robot_id, "laser": LASER, "config": FAST_CONFIG}
        response = client.post("/api/v1/sessions", json=body)
        assert response.status_code == 201, response.text
        return response.json()["id"]


def _stats(server, session_id: str) -> dict:
    with server.client() as client:
        return client.get(f"/api/v1/sessions/{session_id}").json()["stats"]


def test_token_bucket_admits_its_capacity_then_its_rate():
    bucket = TokenBucket(rate_hz=10.0, capacity=5.0)
    now = bucket._updated
    assert bucket.take(8, now) == 5  # a full bucket: the burst
    assert bucket.take(1, now) == 0  # empty
    assert bucket.take(3, now + 0.25) == 2  # 0.25 s at 10 Hz refills 2.5 tokens
    assert bucket.take(100, now + 1000.0) == 5  # never more than the capacity saved up


def test_a_rest_batch_over_the_limit_keeps_its_first_scans_and_counts_the_rest(server):
    session_id = _create(server, "batch-robot")
    drive = list(simulated_drive(3 * CAPACITY))
    odometry = [body for kind, body in drive if kind == "odometry"]
    scans = [body for kind, body in drive if kind == "scan"]
    with server.client() as client:
        assert (
            client.post(f"/api/v1/sessions/{session_id}/odometry", json=odometry).json()[
                "rate_limited"
            ]
            == 0
        )
        response = client.post(f"/api/v1/sessions/{session_id}/scans?wait=true", json=scans)
    assert response.status_code == 200, response.text
    result = response.json()
    # A fresh session's bucket is full: exactly its capacity gets in, in order.
    assert result["accepted"] == CAPACITY and result["rate_limited"] == 2 * CAPACITY
    poses = result["poses"]
    assert all(p is not None for p in poses[:CAPACITY]) and poses[CAPACITY:] == [None] * (
        2 * CAPACITY
    )
    stats = _stats(server, session_id)
    assert stats["scans_rate_limited"] == 2 * CAPACITY and stats["scans_received"] == CAPACITY
    assert stats["scans_processed"] == CAPACITY


def test_a_flooding_neighbour_is_rate_limited_and_the_calm_robot_loses_nothing(server):
    flooder, calm = _create(server, "flood-robot"), _create(server, "calm-robot")
    flood = [(kind, body) for kind, body in simulated_drive(400)]
    flood_scans = sum(1 for kind, _ in flood if kind == "scan")
    replies: list[dict] = []
    flood_window: list[float] = []

    def run_flooder() -> None:
        with connect(f"{server.ws_url}/api/v1/sessions/{flooder}/ingest") as robot:
            flood_window.append(time.monotonic())
            for index, (kind, body) in enumerate(flood):  # as fast as the socket takes them
                robot.send(json.dumps({"type": kind, "id": index, **body}))
            while len(replies) < flood_scans:  # exactly one answer per scan
                replies.append(json.loads(robot.recv(timeout=60)))
            flood_window.append(time.monotonic())  # every scan was admitted or refused by now

    thread = threading.Thread(target=run_flooder, name="flooder")
    thread.start()
    calm_poses = []
    with connect(f"{server.ws_url}/api/v1/sessions/{calm}/ingest") as robot:
        for index, (kind, body) in enumerate(simulated_drive(30)):
            robot.send(json.dumps({"type": kind, "id": index, **body}))
            if kind == "scan":
                calm_poses.append(json.loads(robot.recv(timeout=60)))
                time.sleep(1.0 / (SCAN_RATE_HZ / 2))  # a real 10 Hz laser, half the limit
    thread.join(120)
    assert not thread.is_alive(), "the flooder did not get an answer for every scan"

    # The calm robot: every scan processed, none dropped, none rate-limited.
    assert [p["type"] for p in calm_poses] == ["pose"] * 30
    calm_stats = _stats(server, calm)
    assert calm_stats["scans_processed"] == 30 and calm_stats["scans_dropped"] == 0
    assert calm_stats["scans_rate_limited"] == 0 and calm_stats["odometry_rate_limited"] == 0

    # The flooder: its excess was dropped unparsed and counted, and it was told per scan.
    limited = [r for r in replies if r["type"] == "dropped" and r["reason"] == "rate_limit"]
    stats = _stats(server, flooder)
    assert len(limited) == stats["scans_rate_limited"] > 0
    assert stats["scans_received"] + stats["scans_rate_limited"] == flood_scans
    # No more got in than the bucket allows over the time the flood took (plus its burst).
    flood_s = flood_window[1] - flood_window[0]
    assert stats["scans_received"] <= CAPACITY + SCAN_RATE_HZ * flood_s + 1
    with server.client() as client:
        text = client.get("/metrics").text
    counted = re.search(r'slam_messages_rate_limited_total\{kind="scan"\} (\S+)', text)
    assert counted is not None and float(counted.group(1)) >= stats["scans_rate_limited"]
