"""Sessions on a real two-node Ray cluster on loopback (``SLAM_BACKEND=ray``), and a node failure.

A head and a second node (``ray start``, 1 CPU each, processes of their own), a real uvicorn
server whose two robots' engines run in Ray actors spread over both nodes; the robots stream over
the ingest WebSocket. Killing the second node's processes (SIGKILL: no goodbye) must move its
session to the head from its last checkpoint: the robot's next scans get poses, the first of them
says ``resumed``, the session's status says so, the other robot never notices, and the map saved
before the failure is still there.
"""

from __future__ import annotations

import json
import time

import pytest

pytest.importorskip("ray", reason="ray is not installed (pip install -e '.[dev]' installs it)")

import ray  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from tests.ray_cluster import ray_cluster, wait_for_nodes  # noqa: E402
from tests.server_fixtures import FAST_CONFIG, LASER, running_server, simulated_drive  # noqa: E402

pytestmark = pytest.mark.slow

SCANS_BEFORE = 30
SCANS_AFTER = 20
REPLY_TIMEOUT_S = 60.0


def _drive(robot, messages, replies: list[dict]) -> None:
    """Send odometry and scans over the ingest socket; wait for each scan's reply."""
    for index, (kind, body) in enumerate(messages):
        robot.send(json.dumps({"type": kind, "id": index, **body}))
        if kind == "scan":
            replies.append(json.loads(robot.recv(timeout=REPLY_TIMEOUT_S)))


def _wait_for_checkpoint(client, session_id: str, after: float) -> None:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        record = next(r for r in client.get("/api/v1/checkpoints").json()["checkpoints"]
                      if r["id"] == session_id)  # fmt: skip
        if (record["checkpoint_at"] or 0) > after:
            return
        time.sleep(0.1)
    raise AssertionError(f"session {session_id} wrote no checkpoint")


def test_a_killed_node_s_session_resumes_on_the_other_node_without_losing_its_map(tmp_path):
    with (
        ray_cluster(n_nodes=2) as cluster,
        running_server(
            tmp_path,
            backend="ray",
            ray_address=cluster.address,
            checkpoint_interval_s=0.5,
            ray_session_cpus=0.25,  # the head's 1 CPU takes the resumed session and one more
        ) as server,
        server.client() as client,
    ):
        wait_for_nodes(2)
        head_node = ray.get_runtime_context().get_node_id()
        ids = [
            client.post("/api/v1/sessions", json={
                "robot_id": f"robot-{i}", "laser": LASER, "config": FAST_CONFIG,
            }).json()["id"]
            for i in range(2)
        ]  # fmt: skip
        nodes = {client.get(f"/api/v1/sessions/{i}").json()["node"]: i for i in ids}
        assert len(nodes) == 2, "the two sessions' actors should be spread over both nodes"
        doomed = next(i for node, i in nodes.items() if node != head_node)
        survivor = nodes[head_node]
        drive = {i: list(simulated_drive(SCANS_BEFORE + SCANS_AFTER)) for i in ids}
        split = {i: 3 * SCANS_BEFORE for i in ids}  # 3 messages per scan in simulated_drive
        sockets = {i: connect(f"{server.ws_url}/api/v1/sessions/{i}/ingest") for i in ids}
        replies: dict[str, list[dict]] = {i: [] for i in ids}
        try:
            for i in ids:
                _drive(sockets[i], drive[i][: split[i]], replies[i])
            assert all(r["type"] == "pose" and r["x"] is not None for r in replies[doomed])
            saved = client.post("/api/v1/maps", json={"session_id": doomed, "name": "wing-b"})
            assert saved.status_code == 201, saved.text
            _wait_for_checkpoint(client, doomed, time.time())

            cluster.kill_node(1)
            before = len(replies[doomed])
            for i in (doomed, survivor):
                _drive(sockets[i], drive[i][split[i] :], replies[i])
        finally:
            for robot in sockets.values():
                robot.close()

        after = replies[doomed][before:]
        assert all(r["type"] == "pose" and r["x"] is not None for r in after), after
        assert after[0]["resumed"] is True, "the first scan after the failure gets a pose"
        assert not any(r["resumed"] for r in after[1:])
        assert not any(r.get("resumed") for r in replies[survivor])
        session = client.get(f"/api/v1/sessions/{doomed}").json()
        assert session["status"] == "resumed", session
        assert session["node"] == head_node
        assert client.get(f"/api/v1/sessions/{survivor}").json()["status"] == "running"
        assert session["map_version"] > 0
        maps = client.get("/api/v1/maps").json()["maps"]
        assert [m["name"] for m in maps] == ["wing-b"]
        resaved = client.post("/api/v1/maps", json={"session_id": doomed, "name": "wing-b-2"})
        assert resaved.status_code == 201, resaved.text

        # A localization session on the map saved before the failure runs in an actor too.
        pose = session["pose"]
        start = {"x": pose["x"], "y": pose["y"], "theta": pose["theta"]}
        body = {"robot_id": "robot-2", "mode": "localization", "map_id": saved.json()["id"],
                "laser": LASER, "config": {"localization": {"particles": 50}},
                "initial_pose": start}  # fmt: skip
        created = client.post("/api/v1/sessions", json=body)
        assert created.status_code == 201, created.text
        assert created.json()["node"] is not None
        scans = [b for kind, b in drive[doomed][split[doomed] :] if kind == "scan"][:3]
        located = client.post(
            f"/api/v1/sessions/{created.json()['id']}/scans?wait=true", json=scans
        )
        assert located.status_code == 200, located.text
        assert all(p is not None and p["x"] is not None for p in located.json()["poses"])
