"""Replay jobs under abuse: gzip bombs in uploads and logs, cancelling every phase."""

from __future__ import annotations

import gzip
import json
import time
from pathlib import Path

from tests.server_fixtures import FAST_CONFIG, running_server

SMALL_LIMITS = {"log_limit_bytes": 256 * 1024, "log_line_limit_bytes": 16 * 1024}


def _flaser_log(path: Path, n_scans: int) -> Path:
    """A plain FLASER log of ``n_scans`` 181-beam scans at 10 Hz (written fast, read slowly)."""
    ranges = " ".join(["2.50"] * 181)
    with path.open("w") as out:
        for i in range(n_scans):
            t = 100.0 + 0.1 * i
            out.write(f"FLASER 181 {ranges} 0 0 0 0 0 0 {t:.3f} host {t:.3f}\n")
    return path


def _upload(client, name: str, content: bytes):
    files = {"file": (name, content, "application/gzip")}
    options = json.dumps({"config": FAST_CONFIG, "speed": "max"})
    return client.post("/api/v1/jobs/upload", files=files, data={"options": options})


def _wait_finished(client, job_id: str, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled", "interrupted"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job did not finish: {job}")


def test_gzip_bomb_uploads_are_refused_and_leave_no_file(tmp_path):
    newlines = gzip.compress(b"# filler\n" * 100_000)  # ~3 KB inflating to 900 KB
    one_line = gzip.compress(b"FLASER " + b"9" * 200_000)  # no newline at all
    with running_server(tmp_path, **SMALL_LIMITS) as server, server.client() as client:
        response = _upload(client, "big.log.gz", newlines)
        assert response.status_code == 413, response.text
        assert "inflates past 262144 bytes" in response.json()["detail"]
        response = _upload(client, "long.log.gz", one_line)
        assert response.status_code == 422, response.text
        assert response.json()["field"] == "file"
        assert response.json()["detail"][0]["msg"].startswith(
            "line 1: line longer than 16384 bytes"
        )
        assert client.get("/api/v1/jobs").json()["jobs"] == []
    assert list((tmp_path / "uploads").iterdir()) == []


def test_a_job_on_a_log_with_an_endless_line_fails_naming_the_line(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    _flaser_log(logs / "bomb.log", 3)
    with (logs / "bomb.log").open("a") as out:
        out.write("FLASER " + "1 " * 100_000)  # 200 KB on one line
    with running_server(tmp_path / "data", logs_dir=logs, **SMALL_LIMITS) as server:
        with server.client() as client:
            job = client.post("/api/v1/jobs", json={"log": "bomb.log", "config": FAST_CONFIG})
            assert job.status_code == 201, job.text
            final = _wait_finished(client, job.json()["id"])
    assert final["status"] == "failed"
    assert "bomb.log:4: line longer than 16384 bytes" in final["error"]


def test_cancel_while_counting_the_scans_of_a_big_log_ends_the_job_promptly(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    _flaser_log(logs / "big.log", 40_000)  # counting alone takes seconds
    with running_server(tmp_path / "data", logs_dir=logs) as server, server.client() as client:
        job = client.post("/api/v1/jobs", json={"log": "big.log", "config": FAST_CONFIG}).json()
        time.sleep(0.5)
        assert client.get(f"/api/v1/jobs/{job['id']}").json()["scans_total"] == 0  # counting
        assert client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 200
        final = _wait_finished(client, job["id"], timeout=30)
    assert final["status"] == "cancelled"
    assert final["scans_total"] == 0  # it stopped while counting
    assert final["session_id"] is None  # and never got to feeding


def test_cancel_of_a_job_waiting_for_the_only_slot_ends_it_promptly(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    _flaser_log(logs / "slow.log", 100)  # 10 s at real time
    settings = {"logs_dir": logs, "max_concurrent_jobs": 1}
    with running_server(tmp_path / "data", **settings) as server, server.client() as client:
        body = {"log": "slow.log", "config": FAST_CONFIG, "speed": "realtime"}
        running = client.post("/api/v1/jobs", json=body).json()
        waiting = client.post("/api/v1/jobs", json=body).json()
        time.sleep(0.5)
        assert client.post(f"/api/v1/jobs/{waiting['id']}/cancel").status_code == 200
        final = _wait_finished(client, waiting["id"], timeout=30)
        # It ended while the first job still held the only slot: it never ran.
        assert client.get(f"/api/v1/jobs/{running['id']}").json()["status"] == "running"
        assert final["status"] == "cancelled" and final["session_id"] is None
        assert client.post(f"/api/v1/jobs/{running['id']}/cancel").status_code == 200
        assert _wait_finished(client, running["id"], timeout=30)["status"] == "cancelled"


def test_finished_jobs_past_retention_lose_their_files_and_uploads(tmp_path):
    log = _flaser_log(tmp_path / "short.log", 5).read_bytes()
    settings = {"job_retention_count": 1, "job_retention_days": 0.0}
    with running_server(tmp_path / "data", **settings) as server, server.client() as client:
        ids = []
        for name in ("first.log", "second.log"):
            response = _upload(client, name, log)
            assert response.status_code == 201, response.text
            ids.append(response.json()["id"])
            assert _wait_finished(client, ids[-1])["status"] == "done"
        uploads = tmp_path / "data" / "uploads"
        assert len(list(uploads.iterdir())) == 2
        assert server.app.state.jobs.sweep() == 1  # what the hourly sweep does
        (kept,) = uploads.iterdir()
        assert kept.name.endswith("second.log")
        assert not (tmp_path / "data" / "jobs" / ids[0]).exists()
        assert client.get(f"/api/v1/jobs/{ids[0]}/trajectory").status_code == 404
        assert client.get(f"/api/v1/jobs/{ids[1]}/trajectory").status_code == 200
        assert {job["id"] for job in client.get("/api/v1/jobs").json()["jobs"]} == set(ids)


def test_leftovers_of_interrupted_uploads_are_removed_at_start(tmp_path):
    uploads = tmp_path / "uploads"
    uploads.mkdir()
    (uploads / ".tmp-0123456789ab-cut.log").write_bytes(b"ODOM 0 0 0 0 0 0 1.0 host")
    (uploads / "0123456789ab-orphan.log").write_bytes(b"no job names this file")
    with running_server(tmp_path):
        assert list(uploads.iterdir()) == []
