"""Maps, replay jobs, checkpoints and restarts: what the server keeps on disk."""

from __future__ import annotations

import io
import json
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image
from websockets.sync.client import connect

from server.storage.files import atomic_directory, atomic_write_bytes, remove_temporaries
from slamcore.io.carmen import CarmenWriter
from slamcore.types import LaserScan, Odometry
from tests.server_fixtures import (
    ANGLE_INCREMENT,
    ANGLE_MIN,
    FAST_CONFIG,
    LASER,
    running_server,
    simulated_drive,
)


def _drive(server, robot_id: str, n_scans: int) -> str:
    with server.client() as client:
        body = {"robot_id": robot_id, "laser": LASER, "config": FAST_CONFIG}
        session_id = client.post("/api/v1/sessions", json=body).json()["id"]
    with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
        for kind, body in simulated_drive(n_scans):
            robot.send(json.dumps({"type": kind, **body}))
            if kind == "scan":
                assert json.loads(robot.recv(timeout=30))["type"] == "pose"
    return session_id


def _write_log(path: Path, n_scans: int) -> Path:
    with CarmenWriter(path) as writer:
        for kind, body in simulated_drive(n_scans):
            if kind == "odometry":
                writer.write_odometry(Odometry.create(**body))
            else:
                scan = LaserScan.create(body["timestamp"], body["ranges"], ANGLE_MIN,
                                        ANGLE_INCREMENT, 0.0, 30.0)  # fmt: skip
                writer.write_laser(scan, sensor="ROBOTLASER1")
    return path


def _wait_job(client, job_id: str, timeout: float = 90.0) -> tuple[dict, list[float]]:
    progress = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        progress.append(job["progress"])
        if job["status"] in ("done", "failed", "cancelled"):
            return job, progress
        time.sleep(0.1)
    raise AssertionError(f"job did not finish: {job}")


def test_saved_map_files_download_and_import_back(tmp_path):
    with running_server(tmp_path) as server, server.client() as client:
        session_id = _drive(server, "mapper", 40)
        response = client.post("/api/v1/maps", json={"session_id": session_id, "name": "ward-3"})
        assert response.status_code == 201, response.text
        saved = response.json()
        assert saved["source_session"] == session_id and saved["trajectory_points"] == 40
        again = client.post("/api/v1/maps", json={"session_id": session_id, "name": "ward-3"})
        assert again.status_code == 409
        files = {k: client.get(saved["files"][k]) for k in ("yaml", "pgm", "png")}
        assert all(r.status_code == 200 for r in files.values())
        description = yaml.safe_load(files["yaml"].text)
        assert description["resolution"] == pytest.approx(saved["resolution"])
        assert description["image"] == "ward-3.pgm"
        (tmp_path / "ward-3.pgm").write_bytes(files["pgm"].content)
        pgm = np.asarray(Image.open(tmp_path / "ward-3.pgm"))
        assert pgm.shape == (saved["height"], saved["width"])
        assert set(np.unique(pgm)) <= {0, 205, 254} and (pgm == 0).sum() > 100
        assert files["png"].content[:8] == b"\x89PNG\r\n\x1a\n"

        imported = client.post(
            "/api/v1/maps/import",
            data={"name": "ward-3-copy"},
            files={
                "yaml_file": ("ward-3.yaml", files["yaml"].content),
                "image_file": ("ward-3.pgm", files["pgm"].content),
            },
        )
        assert imported.status_code == 201, imported.text
        copy = imported.json()
        assert (copy["width"], copy["height"]) == (saved["width"], saved["height"])
        assert copy["origin"] == pytest.approx(saved["origin"])
        copy_pgm = client.get(copy["files"]["pgm"]).content
        (tmp_path / "copy.pgm").write_bytes(copy_pgm)
        np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "copy.pgm")), pgm)
        bad = client.post(
            "/api/v1/maps/import",
            data={"name": "broken"},
            files={"yaml_file": ("x.yaml", b"resolution: [oops"), "image_file": ("x.pgm", b"")},
        )
        assert bad.status_code == 400
        names = [m["name"] for m in client.get("/api/v1/maps").json()["maps"]]
        assert names == ["ward-3-copy", "ward-3"]
        assert client.delete(f"/api/v1/maps/{copy['id']}").status_code == 204
        assert client.get(copy["files"]["yaml"]).status_code == 404
        stopped = client.delete(f"/api/v1/sessions/{session_id}?save_map_as=ward-3-final")
        assert stopped.status_code == 200 and stopped.json()["status"] == "stopped"
        assert client.get(f"/api/v1/sessions/{session_id}").status_code == 404
        names = [m["name"] for m in client.get("/api/v1/maps").json()["maps"]]
        assert names[0] == "ward-3-final"


def test_replay_job_runs_to_completion_with_progress_and_restart_keeps_it(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    _write_log(logs / "room.log", 60)
    data = tmp_path / "data"
    with running_server(data, logs_dir=logs) as server, server.client() as client:
        listed = client.get("/api/v1/logs").json()["logs"]
        assert listed == [{"name": "room.log", "size": (logs / "room.log").stat().st_size}]
        response = client.post("/api/v1/jobs", json={"log": "room.log", "speed": 20.0,
                                                     "config": FAST_CONFIG})  # fmt: skip
        assert response.status_code == 201, response.text
        job, progress = _wait_job(client, response.json()["id"])
        assert job["status"] == "done", job
        assert job["scans_total"] == 60 and job["scans_done"] == 60 and job["progress"] == 100
        assert any(0 < p < 100 for p in progress), progress
        assert job["scans_per_s"] > 0
        trajectory = client.get(job["result"]["trajectory"]).text.strip().splitlines()
        assert len(trajectory) == 60
        map_id = job["result"]["map_id"]
        assert client.get(f"/api/v1/maps/{map_id}.pgm").status_code == 200
        uploaded = client.post(
            "/api/v1/jobs/upload",
            files={"file": ("mine.log", (logs / "room.log").read_bytes())},
            data={"options": json.dumps({"config": FAST_CONFIG, "max_scans": 10})},
        )
        assert uploaded.status_code == 201, uploaded.text
        upload_job, _ = _wait_job(client, uploaded.json()["id"])
        assert upload_job["status"] == "done" and upload_job["scans_done"] == 10
    # Restart on the same data folder: maps and job history are all there.
    with running_server(data, logs_dir=logs) as server, server.client() as client:
        jobs = {j["id"]: j for j in client.get("/api/v1/jobs").json()["jobs"]}
        assert jobs[job["id"]]["status"] == "done" and jobs[job["id"]]["result"]["map_id"] == map_id
        assert upload_job["id"] in jobs
        maps = {m["id"] for m in client.get("/api/v1/maps").json()["maps"]}
        assert map_id in maps
        assert client.get(f"/api/v1/maps/{map_id}.yaml").status_code == 200


def test_replay_of_a_real_intel_log_scores_against_relations(tmp_path, datasets):
    with running_server(tmp_path, logs_dir=datasets) as server, server.client() as client:
        body = {"log": "intel/intel-910-rawodom.clf", "ground_truth": "intel/intel.relations",
                "config": FAST_CONFIG, "max_scans": 110}  # fmt: skip
        job, _ = _wait_job(client, client.post("/api/v1/jobs", json=body).json()["id"], 120)
        assert job["status"] == "done", job
        metrics = job["result"]["metrics"]
        assert metrics["metric"] == "relations" and metrics["n_matched"] >= 5
        assert metrics["trans_mean_m"] < 1.0


def test_cancelled_job_stops_and_says_so(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    _write_log(logs / "long.log", 100)
    with running_server(tmp_path / "data", logs_dir=logs) as server, server.client() as client:
        job = client.post("/api/v1/jobs", json={"log": "long.log", "speed": "realtime",
                                                "config": FAST_CONFIG}).json()  # fmt: skip
        time.sleep(0.5)
        assert client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 200
        final, _ = _wait_job(client, job["id"], 30)
        assert final["status"] == "cancelled" and final["scans_done"] < 100
        assert client.post(f"/api/v1/jobs/{job['id']}/cancel").status_code == 409


def test_checkpointed_session_resumes_after_restart(tmp_path):
    with running_server(tmp_path, checkpoint_interval_s=0.2) as server:
        session_id = _drive(server, "night-shift", 30)
        time.sleep(0.6)
        _drive_more = list(simulated_drive(31))[-3:]  # one more scan triggers a checkpoint
        with connect(f"{server.ws_url}/api/v1/sessions/{session_id}/ingest") as robot:
            for kind, body in _drive_more:
                robot.send(json.dumps({"type": kind, **body}))
            robot.recv(timeout=30)
        with server.client() as client:
            before = client.get(f"/api/v1/sessions/{session_id}").json()
        assert before["checkpoint_at"] is not None
    with running_server(tmp_path) as server, server.client() as client:
        stored = client.get("/api/v1/checkpoints").json()["checkpoints"]
        assert [c["id"] for c in stored] == [session_id] and not stored[0]["live"]
        resumed = client.post(f"/api/v1/checkpoints/{session_id}/resume")
        assert resumed.status_code == 200, resumed.text
        assert resumed.json()["robot_id"] == "night-shift"
        pose = client.get(f"/api/v1/sessions/{session_id}").json()
        assert pose["status"] == "running"
        assert client.post(f"/api/v1/checkpoints/{session_id}/resume").status_code == 409


def test_interrupted_writes_leave_no_half_files(tmp_path):
    target = tmp_path / "maps" / "abc"
    with pytest.raises(RuntimeError), atomic_directory(target) as folder:
        (folder / "half.pgm").write_bytes(b"P5 partial")
        raise RuntimeError("crash in the middle of a save")
    assert not target.exists() and list((tmp_path / "maps").iterdir()) == []
    atomic_write_bytes(tmp_path / "a.bin", b"complete")
    (tmp_path / ".tmp-leftover-a.bin").write_bytes(b"half")
    assert remove_temporaries(tmp_path) == 1
    assert (tmp_path / "a.bin").read_bytes() == b"complete"


def test_index_is_sqlite_in_wal_mode(tmp_path):
    with running_server(tmp_path) as server:
        assert server.app.state.store.journal_mode() == "wal"


def test_restart_after_a_crash_mid_save_cleans_up_and_reindexes(tmp_path):
    with running_server(tmp_path) as server, server.client() as client:
        session_id = _drive(server, "crashy", 10)
        saved = client.post("/api/v1/maps", json={"session_id": session_id, "name": "kept"}).json()
        # A crash while writing another map leaves a temporary folder with half a file ...
        half = tmp_path / "maps" / ".tmp-0123-deadbeef0000"
        half.mkdir()
        (half / "half.pgm").write_bytes(b"P5\n10 10\n255\n" + b"\x00" * 7)
        # ... and a crash between the folder rename and the index insert loses the index row.
        server.app.state.store.delete_map(saved["id"])
    with running_server(tmp_path) as server, server.client() as client:
        maps = client.get("/api/v1/maps").json()["maps"]
        assert [m["id"] for m in maps] == [saved["id"]]
        assert client.get(saved["files"]["pgm"]).status_code == 200
        assert not half.exists()


def test_concurrent_saves_under_one_name_acknowledge_exactly_one(tmp_path):
    with running_server(tmp_path) as server:
        session_id = _drive(server, "racer", 15)
        body = {"session_id": session_id, "name": "ward-7"}

        def save(_):
            with server.client() as client:
                return client.post("/api/v1/maps", json=body)

        with ThreadPoolExecutor(8) as pool:
            responses = list(pool.map(save, range(8)))
        codes = sorted(r.status_code for r in responses)
        assert codes == [201] + [409] * 7, [r.text for r in responses]
        for response in responses:
            if response.status_code == 409:
                assert response.json()["field"] == "name" and "ward-7" in response.json()["detail"]
        (winner,) = [r.json() for r in responses if r.status_code == 201]
        with server.client() as client:
            assert client.get(f"/api/v1/maps/{winner['id']}").status_code == 200
            assert client.get(winner["files"]["pgm"]).status_code == 200
    folders = [p.name for p in (tmp_path / "maps").iterdir()]
    assert folders == [winner["id"]]
    with running_server(tmp_path) as server, server.client() as client:
        maps = client.get("/api/v1/maps").json()["maps"]
        assert [(m["id"], m["name"]) for m in maps] == [(winner["id"], "ward-7")]


def test_saving_a_map_before_any_scan_is_a_conflict_and_leaves_the_session_running(tmp_path):
    with running_server(tmp_path) as server, server.client() as client:
        body = {"robot_id": "fresh", "laser": LASER, "config": FAST_CONFIG}
        session_id = client.post("/api/v1/sessions", json=body).json()["id"]
        saved = client.post("/api/v1/maps", json={"session_id": session_id, "name": "empty"})
        assert saved.status_code == 409, saved.text
        assert saved.json()["field"] == "session_id" and "no map yet" in saved.json()["detail"]
        stopped = client.delete(f"/api/v1/sessions/{session_id}?save_map_as=empty")
        assert stopped.status_code == 409, stopped.text
        assert client.get(f"/api/v1/sessions/{session_id}").json()["status"] == "running"
        assert client.get("/api/v1/maps").json()["maps"] == []
        assert client.delete(f"/api/v1/sessions/{session_id}").status_code == 200


def test_a_log_name_longer_than_a_file_name_can_be_is_a_422_naming_the_field(tmp_path):
    with running_server(tmp_path) as server, server.client() as client:
        for field, value in (("log", "a" * 300), ("ground_truth", "intel/" + "b" * 300)):
            body = {"log": "room.log", field: value}
            response = client.post("/api/v1/jobs", json=body)
            assert response.status_code == 422, response.text
            assert response.json()["field"] == field


def _png(width: int, height: int) -> bytes:
    buffer = io.BytesIO()
    Image.new("L", (width, height), 254).save(buffer, format="PNG")
    return buffer.getvalue()


def _import(client, name: str, image: bytes, resolution=0.05, origin=(0.0, 0.0, 0.0)):
    description = {"image": "map.png", "resolution": resolution, "origin": list(origin),
                   "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}  # fmt: skip
    files = {"yaml_file": ("map.yaml", yaml.safe_dump(description).encode()),
             "image_file": ("map.png", image)}  # fmt: skip
    return client.post("/api/v1/maps/import", data={"name": name}, files=files)


def test_map_import_refuses_too_many_cells_before_decoding_and_bounds_resolution_and_origin(
    tmp_path,
):
    with running_server(tmp_path, max_import_cells=10_000) as server, server.client() as client:
        assert _import(client, "small", _png(100, 100)).status_code == 201
        refused = _import(client, "big", _png(101, 100))
        assert refused.status_code == 413, refused.text
        assert refused.json()["field"] == "image_file" and "10000" in refused.json()["detail"]
        for field, value in (("resolution", 1e-9), ("resolution", 1000.0), ("origin", 1e12)):
            options = {"resolution": value} if field == "resolution" else {"origin": (value, 0, 0)}
            response = _import(client, f"bad-{field}", _png(10, 10), **options)
            assert response.status_code == 400, response.text
            assert response.json()["field"] == f"yaml_file.{field}"
        assert [m["name"] for m in client.get("/api/v1/maps").json()["maps"]] == ["small"]


def test_png_bomb_import_is_refused_at_once_by_the_default_cell_cap(tmp_path):
    bomb = _png(9000, 9000)  # 81 M cells in about 100 kB
    assert len(bomb) < 200_000
    with running_server(tmp_path) as server, server.client() as client:
        response = _import(client, "bomb", bomb)
        assert response.status_code == 413, response.text
        assert response.json()["field"] == "image_file", response.text


def _status_before_the_body_is_sent(url: str, path: str, token: str | None) -> int | None:
    """Send an upload's headers and its first 64 kB of 8 MB; the status that comes back (None
    if the server waits for the rest of the body)."""
    host, port = url.removeprefix("http://").split(":")
    auth = f"Authorization: Bearer {token}\r\n" if token else ""
    head = (f"POST {path} HTTP/1.1\r\nHost: {host}\r\n{auth}Content-Length: {8 << 20}\r\n"
            "Content-Type: multipart/form-data; boundary=xyz\r\n\r\n"
            "--xyz\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.log\"\r\n"
            "Content-Type: application/octet-stream\r\n\r\n")  # fmt: skip
    with socket.create_connection((host, int(port)), timeout=5) as sock:
        sock.sendall(head.encode() + b"x" * 65536)
        try:
            status_line = sock.recv(4096).split(b"\r\n", 1)[0]
        except TimeoutError:
            return None
    return int(status_line.split()[1])


def test_unauthenticated_uploads_are_refused_before_the_body_is_read(tmp_path):
    tokens = {"operator_tokens": ["op-token"], "viewer_tokens": ["view-token"]}
    with running_server(tmp_path, **tokens) as server:
        before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
        for path in ("/api/v1/jobs/upload", "/api/v1/maps/import"):
            assert _status_before_the_body_is_sent(server.url, path, None) == 401
            assert _status_before_the_body_is_sent(server.url, path, "view-token") == 403
        with server.client() as client:
            upload = client.post("/api/v1/jobs/upload", files={"file": ("a.log", b"x" * 50_000)})
            assert upload.status_code == 401
        assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
        with server.client("op-token") as client:
            assert _import(client, "allowed", _png(10, 10)).status_code == 201


def test_log_list_hides_symlinks_that_lead_out_of_the_logs_folder(tmp_path):
    logs = tmp_path / "logs"
    (logs / "ward").mkdir(parents=True)
    (logs / "room.log").write_text("x\n")
    (tmp_path / "secret.log").write_text("not for viewers\n")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "other.log").write_text("x\n")
    (logs / "alias.log").symlink_to(logs / "room.log")
    (logs / "outside.log").symlink_to(tmp_path / "secret.log")
    (logs / "ward" / "far").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    with running_server(tmp_path / "data", logs_dir=logs) as server, server.client() as client:
        names = [log["name"] for log in client.get("/api/v1/logs").json()["logs"]]
        assert names == ["alias.log", "room.log"]
        refused = client.post("/api/v1/jobs", json={"log": "outside.log"})
        assert refused.status_code == 400 and refused.json()["field"] == "log"
