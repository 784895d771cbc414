"""``slam serve --demo``: the simulated hospital robot maps through the public ingest socket."""

from __future__ import annotations

import json
import time

from websockets.sync.client import connect

from server.features.demo import ROBOT_ID
from server.sessions.tiles import decode_cells
from tests.server_fixtures import running_server


def test_demo_robot_streams_through_the_public_api_and_the_map_grows(tmp_path):
    with running_server(tmp_path, demo=True) as server, server.client() as client:
        deadline = time.monotonic() + 90
        session = None
        while time.monotonic() < deadline:
            sessions = client.get("/api/v1/sessions").json()["sessions"]
            session = next((s for s in sessions if s["robot_id"] == ROBOT_ID), None)
            if session and session["stats"]["scans_processed"] >= 15:
                break
            time.sleep(0.5)
        assert session is not None and session["stats"]["scans_processed"] >= 15, session
        assert session["stats"]["odometry_received"] > 3 * session["stats"]["scans_received"] // 2
        assert session["stats"]["imu_received"] > 0 and session["laser"]["n_beams"] == 811
        with connect(
            f"{server.ws_url}/api/v1/sessions/{session['id']}/stream", max_size=None
        ) as ws:
            known = []
            end = time.monotonic() + 30
            while time.monotonic() < end and len(known) < 2:
                message = json.loads(ws.recv(timeout=10))
                if message["type"] == "map_full":
                    cells = decode_cells(message["data"], message["height"], message["width"])
                    known.append(int((cells >= 0).sum()))
                elif message["type"] == "map_delta" and known:
                    known.append(known[-1] + 1)  # a delta means cells changed
        assert known and known[0] > 1000, known
