"""``kill -9`` of a real server process during map saves and a replay job, then a restart.

The server runs as ``slam serve`` in its own process on a temporary data folder. It is killed
(SIGKILL: no shutdown code runs) while several clients save maps and a replay job runs, and
started again on the same folder. Nothing acknowledged may be lost, no half-written file may
remain, the index must pass SQLite's integrity check, and the job must end ``interrupted``.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import yaml

from server.storage.files import TEMP_PREFIX
from tests.server_fixtures import FAST_CONFIG, free_port, mapping_session

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 240.0
SAVERS = 3
ACKS_BEFORE_KILL = 6


@contextlib.contextmanager
def slam_serve(data_dir: Path) -> Iterator[tuple[str, subprocess.Popen]]:
    """``slam serve`` on a free port (a process of its own); killed at the end if still alive."""
    port = free_port()
    env = dict(os.environ, SLAM_CHECKPOINT_INTERVAL_S="0", PYTHONPATH=str(ROOT))
    command = [sys.executable, "-c", "from server.cli import main; main()", "serve",
               "--port", str(port), "--data-dir", str(data_dir), "--no-viser",
               "--log-level", "warning"]  # fmt: skip
    process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while True:
            assert process.poll() is None, "slam serve exited during its start"
            assert time.monotonic() < deadline, "slam serve did not become ready"
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"{url}/readyz", timeout=5).status_code == 200:
                    break
            time.sleep(0.2)
        yield url, process
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(30)


def _write_log(path: Path, n_scans: int) -> None:
    """A FLASER log of ``n_scans`` 181-beam scans at 10 Hz."""
    ranges = " ".join(["2.50"] * 181)
    lines = [
        f"FLASER 181 {ranges} 0 0 0 0 0 0 {100 + 0.1 * i:.3f} host {100 + 0.1 * i:.3f}\n"
        for i in range(n_scans)
    ]
    path.write_text("".join(lines))


def _save_until_killed(url: str, session_id: str, worker: int, acked: list, refused: list, stop):
    """Save maps one after another; record each acknowledged (201) save, and any refusal."""
    with httpx.Client(base_url=url, timeout=30) as client:
        for index in range(10_000):
            if stop.is_set():
                return
            name = f"crash-{worker}-{index}"
            try:
                response = client.post(
                    "/api/v1/maps", json={"session_id": session_id, "name": name}
                )
            except httpx.HTTPError:  # the server died under this request: not acknowledged
                return
            if response.status_code != 201:
                refused.append(response.text)
                return
            acked.append(response.json())


def _check_no_half_files(data_dir: Path) -> None:
    leftovers = [p for p in data_dir.rglob("*") if p.name.startswith(TEMP_PREFIX)]
    assert leftovers == [], leftovers
    with sqlite3.connect(data_dir / "index.sqlite") as index:
        assert index.execute("PRAGMA integrity_check").fetchone() == ("ok",)


def test_kill_9_during_map_saves_and_a_replay_loses_nothing_acknowledged(tmp_path):
    data_dir = tmp_path / "data"
    (data_dir / "logs").mkdir(parents=True)
    _write_log(data_dir / "logs" / "long.log", 600)  # a minute at real time: still running
    acked: list[dict] = []
    refused: list[str] = []
    with slam_serve(data_dir) as (url, process), httpx.Client(base_url=url, timeout=60) as client:
        job = client.post("/api/v1/jobs", json={"log": "long.log", "speed": "realtime",
                                                "config": FAST_CONFIG})  # fmt: skip
        assert job.status_code == 201, job.text
        job_id = job.json()["id"]
        session_id = mapping_session(client, "crash-robot", 20)
        stop = threading.Event()
        savers = [
            threading.Thread(
                target=_save_until_killed, args=(url, session_id, w, acked, refused, stop)
            )
            for w in range(SAVERS)
        ]
        for saver in savers:
            saver.start()
        deadline = time.monotonic() + 120  # generous: the job builds its engine first
        running = client.get(f"/api/v1/jobs/{job_id}").json()
        while time.monotonic() < deadline and not refused:
            if len(acked) >= ACKS_BEFORE_KILL and running["scans_done"] > 0:
                break
            time.sleep(0.05)
            running = client.get(f"/api/v1/jobs/{job_id}").json()
        os.kill(process.pid, signal.SIGKILL)  # saves in flight, the job mid-replay
        process.wait(30)
        stop.set()
        for saver in savers:
            saver.join(60)
    assert refused == [] and len(acked) >= ACKS_BEFORE_KILL, refused
    assert running["status"] == "running" and running["scans_done"] < running["scans_total"]

    with slam_serve(data_dir) as (url, _), httpx.Client(base_url=url, timeout=60) as client:
        _check_no_half_files(data_dir)
        stored = {meta["id"]: meta for meta in client.get("/api/v1/maps").json()["maps"]}
        for meta in acked:  # every acknowledged save, under its name, with whole files
            assert stored.get(meta["id"], {}).get("name") == meta["name"], meta
            described = yaml.safe_load(client.get(f"/api/v1/maps/{meta['id']}.yaml").text)
            assert described["resolution"] == pytest.approx(meta["resolution"])
            pgm = client.get(f"/api/v1/maps/{meta['id']}.pgm").content
            assert pgm.startswith(b"P5") and len(pgm) > meta["width"] * meta["height"]
        # No folder without its index row, no row without its folder.
        folders = {p.name for p in (data_dir / "maps").iterdir() if p.is_dir()}
        assert folders == set(stored)
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        assert job["status"] == "interrupted" and job["finished_at"] is not None, job
        # The restarted server works: a new save under a fresh name is acknowledged.
        session_id = mapping_session(client, "crash-robot", 20)
        saved = client.post("/api/v1/maps", json={"session_id": session_id, "name": "after"})
        assert saved.status_code == 201, saved.text
