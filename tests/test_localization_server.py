"""Issue 14 end to end: ``slam localize``, localization replay jobs, the score on a real server."""

from __future__ import annotations

import json
import math
import re
import time

import numpy as np
import pytest
from typer.testing import CliRunner
from websockets.sync.client import connect

from slamcore.cli import app
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from tests.server_fixtures import running_server

runner = CliRunner()
START = "3.0,6.8,0.0"
"""The office route's start pose (x, y, theta)."""


@pytest.fixture(scope="module")
def office_run(tmp_path_factory):
    """30 s of the simulated office: CARMEN log, TUM truth and the true map (ROS YAML + PGM)."""
    world = make_world("office", seed=0)
    assert ",".join(f"{v:.1f}" for v in world.start_pose()) == START
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=2)
    return sim.write(tmp_path_factory.mktemp("office"), duration_s=30.0)


def test_slam_localize_writes_the_trajectory_and_the_scores(office_run, tmp_path):
    out = tmp_path / "run"
    args = ["localize", str(office_run["log"]), "--map", str(office_run["map"]),
            "--initial-pose", START, "--gt", str(office_run["truth"]),
            "--out", str(out)]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    trajectory = np.loadtxt(tmp_path / "run.tum")
    scores = np.loadtxt(tmp_path / "run.scores.csv", delimiter=",", skiprows=1)
    assert trajectory.shape == (451, 8) and scores.shape == (451, 2)
    np.testing.assert_allclose(scores[:, 0], trajectory[:, 0], atol=1e-6)
    assert ((scores[:, 1] >= 0) & (scores[:, 1] <= 1)).all()
    # measured: 97 % of the scans score above 0.8, ATE 0.059 m
    assert np.mean(scores[:, 1] > 0.8) > 0.8
    rmse = float(re.search(r"translation RMSE ([0-9.]+) m", result.output).group(1))
    assert rmse < 0.15


@pytest.mark.parametrize("pose", ["3,4", "3,x,0", "1,2,nan"])
def test_slam_localize_refuses_a_bad_initial_pose_naming_the_option(office_run, pose):
    args = ["localize", str(office_run["log"]), "--map", str(office_run["map"]),
            "--initial-pose", pose]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    assert "--initial-pose" in result.output


def _import_map(client, office_run) -> str:
    files = {"yaml_file": ("office.yaml", office_run["map"].read_bytes()),
             "image_file": ("office.pgm", office_run["map_image"].read_bytes())}  # fmt: skip
    response = client.post("/api/v1/maps/import", data={"name": "office"}, files=files)
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _wait_job(client, job_id: str, timeout: float = 300.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled", "interrupted"):
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} did not finish: {job}")


def test_a_localization_replay_job_writes_the_trajectory_and_the_score(office_run, tmp_path):
    logs = office_run["log"].parent
    with running_server(tmp_path / "data", logs_dir=logs) as server, server.client() as client:
        map_id = _import_map(client, office_run)
        maps_before = len(client.get("/api/v1/maps").json()["maps"])
        x, y, theta = (float(v) for v in START.split(","))
        body = {"log": office_run["log"].name, "mode": "localization", "map_id": map_id,
                "initial_pose": {"x": x, "y": y, "theta": theta},
                "ground_truth": office_run["truth"].name}  # fmt: skip
        response = client.post("/api/v1/jobs", json=body)
        assert response.status_code == 201, response.text
        job = _wait_job(client, response.json()["id"])
        assert job["status"] == "done", job
        result = job["result"]
        assert result["map_id"] == map_id  # it localized on the map, it made none
        assert len(client.get("/api/v1/maps").json()["maps"]) == maps_before
        summary = result["localization"]
        assert summary["scans"] == 451 and summary["fraction_above_0_8"] > 0.8
        assert 0.0 <= summary["score_min"] <= summary["score_mean"] <= 1.0
        assert result["metrics"]["trans_rmse_m"] < 0.15, result["metrics"]
        tum = client.get(result["trajectory"]).text
        assert len([line for line in tum.splitlines() if line[:1].isdigit()]) == 451
        # bad input names the field
        bad = client.post("/api/v1/jobs", json={"log": office_run["log"].name,
                                                "mode": "localization"})  # fmt: skip
        assert bad.status_code == 400 and bad.json()["field"] == "map_id"
        bad = client.post("/api/v1/jobs", json={"log": office_run["log"].name, "map_id": map_id})
        assert bad.status_code == 400 and bad.json()["field"] == "map_id"
        body = {"log": office_run["log"].name, "mode": "localization", "map_id": "nope"}
        assert client.post("/api/v1/jobs", json=body).status_code == 404
        body = {"log": office_run["log"].name, "mode": "localization", "map_id": map_id,
                "config": {"localization": {"kld_err": 2}}}  # fmt: skip
        response = client.post("/api/v1/jobs", json=body)
        assert response.status_code == 422 and "kld_err" in response.text


def _json_ranges(ranges: np.ndarray) -> list[float | None]:
    return [float(r) if math.isfinite(r) else None for r in np.round(ranges, 4)]


def test_the_score_streams_with_the_pose_and_is_a_metric_and_an_alarm(office_run, tmp_path):
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=3)
    x, y, theta = world.start_pose()
    with running_server(tmp_path / "data") as server, server.client() as client:
        map_id = _import_map(client, office_run)
        sessions = {}
        # "tight": an alarm at a score below 1.0 after 0 s always rings; "normal": the default
        for name, extra in (("normal", {}), ("tight", {"score_alarm": 1.0, "score_alarm_s": 0})):
            body = {"robot_id": f"loc-{name}", "mode": "localization", "map_id": map_id,
                    "laser": sim.laser_spec.to_dict(),
                    "initial_pose": {"x": x, "y": y, "theta": theta},
                    "config": {"localization": {"particles": 300, **extra}}}  # fmt: skip
            response = client.post("/api/v1/sessions", json=body)
            assert response.status_code == 201, response.text
            sessions[name] = response.json()["id"]
        viewer = connect(f"{server.ws_url}/api/v1/sessions/{sessions['normal']}/stream")
        odometry, scans = [], 0
        for event in sim.stream():
            if event.kind == "odom":
                o = event.message
                odometry.append({"timestamp": o.timestamp, "x": o.x, "y": o.y, "theta": o.theta})
            elif event.kind == "scan":
                scan = {"timestamp": event.message.timestamp,
                        "ranges": _json_ranges(event.message.ranges)}  # fmt: skip
                for session_id in sessions.values():
                    base = f"/api/v1/sessions/{session_id}"
                    assert client.post(f"{base}/odometry", json=odometry).status_code == 200
                    response = client.post(f"{base}/scans?wait=true", json=scan)
                    assert response.status_code == 200, response.text
                odometry, scans = [], scans + 1
                if scans >= 60:
                    break
        pose = None
        while pose is None:
            message = json.loads(viewer.recv(timeout=30))
            pose = message if message["type"] == "pose" else None
        viewer.close()
        assert pose["positionInitialized"] is True
        assert 0.8 < pose["localizationScore"] <= 1.0
        normal = client.get(f"/api/v1/sessions/{sessions['normal']}").json()
        tight = client.get(f"/api/v1/sessions/{sessions['tight']}").json()
        assert "localization" not in normal["warnings"]
        assert "localization score" in tight["warnings"]["localization"]
        assert tight["pose"]["localizationScore"] < 1.0
        metrics = client.get("/metrics").text
        for name, session_id in sessions.items():
            line = f'slam_session_localization_score{{session="{session_id}"}}'
            assert line in metrics, name
            warning = f'slam_session_warnings{{session="{session_id}",topic="localization"}}'
            assert f"{warning} {1.0 if name == 'tight' else 0.0}" in metrics
        mapping = client.post("/api/v1/sessions", json={"robot_id": "map-1"}).json()
        assert mapping["pose"] is None  # a mapping session has no score (and no series)
        assert f'slam_session_localization_score{{session="{mapping["id"]}"}}' not in metrics


def test_one_call_finishes_mapping_saves_the_map_and_localizes_on_it_from_the_pose(tmp_path):
    world = make_world("office", seed=0)
    sim = Simulator(world, lidar=LIDAR_PRESETS["tim781"], seed=6)
    with running_server(tmp_path / "data") as server, server.client() as client:
        body = {"robot_id": "ward-1", "laser": sim.laser_spec.to_dict(),
                "config": {"filter": {"particles": 10}}}  # fmt: skip
        session_id = client.post("/api/v1/sessions", json=body).json()["id"]
        base = f"/api/v1/sessions/{session_id}"
        early = client.post(f"{base}/localize", json={"map_name": "too-early"})
        assert early.status_code == 409 and early.json()["field"] == "pose"
        odometry, errors, switched, before, scores = [], [], None, None, []
        for event in sim.stream():
            if event.kind == "odom":
                o = event.message
                odometry.append({"timestamp": o.timestamp, "x": o.x, "y": o.y, "theta": o.theta})
                continue
            if event.kind != "scan":
                continue
            assert client.post(f"{base}/odometry", json=odometry).status_code == 200
            odometry = []
            scan = {"timestamp": event.message.timestamp,
                    "ranges": _json_ranges(event.message.ranges)}  # fmt: skip
            response = client.post(f"{base}/scans?wait=true", json=scan)
            assert response.status_code == 200, response.text
            pose = response.json()["poses"][0]
            truth = event.true_pose
            if switched is None and len(errors) == 150:
                before = pose
                bad = client.post(f"{base}/localize", json={"map_name": "ward",
                                  "config": {"localization": {"kld_z": -1}}})  # fmt: skip
                assert bad.status_code == 422 and "kld_z" in bad.text
                response = client.post(f"{base}/localize", json={"map_name": "ward"})
                assert response.status_code == 200, response.text
                switched = response.json()
            errors.append(math.hypot(pose["x"] - truth.x, pose["y"] - truth.y))
            scores.append(pose["localizationScore"])
            if len(errors) >= 250:
                break
        assert switched["id"] == session_id and switched["mode"] == "localization"
        saved = client.get(f"/api/v1/maps/{switched['map_id']}").json()
        assert saved["name"] == "ward"
        first = client.get(base).json()
        assert first["mode"] == "localization" and first["pose"]["positionInitialized"] is True
        # the localizer starts where mapping left off and keeps tracking on the saved map
        mapping_error = np.array(errors[100:150])
        localization_error = np.array(errors[151:])
        assert abs(np.mean(localization_error[:10]) - mapping_error[-1]) < 0.15, before
        assert localization_error.max() < mapping_error.max() + 0.15
        assert all(score is None for score in scores[:151])  # mapping does not score itself
        # measured: mean 0.90 over the first 20 scans, 0.78 over all 99; the robot drives on into
        # rooms that mapping had not seen yet, where fewer beams hit the saved map's walls
        assert np.mean(scores[151:171]) > 0.7, scores[151:171]
        again = client.post(f"{base}/localize", json={"map_name": "ward-2"})
        assert again.status_code == 409 and again.json()["field"] == "mode"
        other = client.post("/api/v1/sessions", json={"robot_id": "ward-2"}).json()
        taken = client.post(f"/api/v1/sessions/{other['id']}/localize", json={"map_name": "ward"})
        assert taken.status_code == 409  # no pose yet, or the name: both refused before any change
        missing = client.post("/api/v1/sessions/nope/localize", json={"map_name": "x"})
        assert missing.status_code == 404
