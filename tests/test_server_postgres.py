"""Two real API servers (uvicorn on loopback) on one real Postgres and one data folder: they share
the map index, and refuse to host one robot twice."""

from __future__ import annotations

import time
from pathlib import Path

from tests.server_fixtures import FAST_CONFIG, LASER, mapping_session, running_server


def test_two_servers_on_one_postgres_share_maps_and_never_host_one_robot_twice(postgres, tmp_path):
    url = postgres.new_database()
    data = tmp_path / "data"
    with (
        running_server(data, database_url=url, server_id="api-a") as server_a,
        running_server(data, database_url=url, server_id="api-b") as server_b,
        server_a.client() as a,
        server_b.client() as b,
    ):
        session_a = mapping_session(a, "robot-1", 20)
        saved = a.post("/api/v1/maps", json={"session_id": session_a, "name": "ward-pg"})
        assert saved.status_code == 201, saved.text
        # B sees A's map in the shared index, with its files (the data folder is shared too).
        listed = b.get("/api/v1/maps").json()["maps"]
        assert [m["id"] for m in listed] == [saved.json()["id"]]
        assert b.get(saved.json()["files"]["pgm"]).status_code == 200

        body = {"robot_id": "robot-1", "laser": LASER, "config": FAST_CONFIG}
        refused = b.post("/api/v1/sessions", json=body)
        assert refused.status_code == 409, refused.text
        assert refused.json()["field"] == "robot_id" and "api-a" in refused.json()["detail"]
        assert b.get("/api/v1/sessions").json()["sessions"] == []

        # A name taken on A is taken on B; another robot is B's to host.
        session_b = mapping_session(b, "robot-2", 20)
        again = b.post("/api/v1/maps", json={"session_id": session_b, "name": "ward-pg"})
        assert again.status_code == 409, again.text
        assert a.post("/api/v1/sessions", json=body | {"robot_id": "robot-2"}).status_code == 409

        # A closes robot-1's session: its claim goes, and B may host the robot now.
        assert a.delete(f"/api/v1/sessions/{session_a}").status_code == 200
        moved = b.post("/api/v1/sessions", json=body)
        assert moved.status_code == 201, moved.text
        assert a.post("/api/v1/sessions", json=body).status_code == 409


def _write_log(path: Path, n_scans: int) -> None:
    """A FLASER log of ``n_scans`` 181-beam scans at 10 Hz."""
    ranges = " ".join(["2.50"] * 181)
    lines = [
        f"FLASER 181 {ranges} 0 0 0 0 0 0 {100 + 0.1 * i:.3f} host {100 + 0.1 * i:.3f}\n"
        for i in range(n_scans)
    ]
    path.write_text("".join(lines))


def test_a_server_starting_on_a_shared_index_leaves_another_servers_running_job_alone(
    postgres, tmp_path
):
    url = postgres.new_database()
    data = tmp_path / "data"
    (data / "logs").mkdir(parents=True)
    _write_log(data / "logs" / "long.log", 600)  # a minute at real time: still running
    with (
        running_server(data, database_url=url, server_id="api-a") as server_a,
        server_a.client() as a,
    ):
        job = a.post("/api/v1/jobs", json={"log": "long.log", "speed": "realtime",
                                           "config": FAST_CONFIG})  # fmt: skip
        assert job.status_code == 201, job.text
        job_id = job.json()["id"]
        deadline = time.monotonic() + 60
        while a.get(f"/api/v1/jobs/{job_id}").json()["status"] != "running":
            assert time.monotonic() < deadline, "the job did not start"
            time.sleep(0.1)
        with running_server(data, database_url=url, server_id="api-b") as server_b:
            with server_b.client() as b:
                assert b.get(f"/api/v1/jobs/{job_id}").json()["status"] == "running"
        assert a.post(f"/api/v1/jobs/{job_id}/cancel").status_code == 200
