"""``slam replay`` and ``slam config`` end to end (real CARMEN log, few scans and particles)."""

from __future__ import annotations

import sys

import numpy as np
import yaml
from typer.testing import CliRunner

from slamcore.cli import app
from slamcore.engine import EngineConfig
from slamcore.engine.replay import log_records

runner = CliRunner()


def test_config_defaults_prints_yaml_that_loads_as_the_defaults():
    result = runner.invoke(app, ["config", "--defaults"])
    assert result.exit_code == 0, result.output
    assert EngineConfig.model_validate(yaml.safe_load(result.output)) == EngineConfig()
    assert "# translation sigma per metre of translation, m/m" in result.output


def test_config_without_arguments_fails_with_one_line():
    result = runner.invoke(app, ["config"])
    assert result.exit_code == 1


def test_replay_never_uses_the_logged_laser_pose(datasets):
    log = datasets / "intel" / "intel-910-rawodom.clf"
    odometry = [m for kind, m in log_records(log) if kind == "odom"][:50]
    from slamcore.io.carmen import read_log

    lasers = [r for r in read_log(log) if r.kind == "laser"][:50]
    for odom, rec in zip(odometry, lasers, strict=True):
        assert (odom.x, odom.y) == (rec.odom_pose.x, rec.odom_pose.y)
        assert (odom.x, odom.y) != (rec.logged_pose.x, rec.logged_pose.y)


def test_replay_writes_map_and_trajectory_and_scores_relations(datasets, tmp_path):
    log = datasets / "intel" / "intel-910-rawodom.clf"
    config = tmp_path / "engine.yaml"
    config.write_text(yaml.safe_dump({"filter": {"particles": 4}}))
    args = [
        "replay", str(log), "--config", str(config), "--particles", "3", "--max-scans", "120",
        "--out-map", str(tmp_path / "intel.yaml"), "--out-traj", str(tmp_path / "intel.tum"),
        "--relations", str(datasets / "intel" / "intel.relations"), "--seed", "2",
    ]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    for name in ("intel.yaml", "intel.pgm", "intel.png", "intel.tum"):
        assert (tmp_path / name).stat().st_size > 0
    rows = np.loadtxt(tmp_path / "intel.tum")
    assert rows.shape == (120, 8)
    assert "relations" in result.output and "scans per second" in result.output
    if sys.platform.startswith("linux"):  # the process's own memory, read from /proc
        assert "process RSS peak / now" in result.output


def test_replay_of_a_missing_file_fails_cleanly(tmp_path):
    result = runner.invoke(app, ["replay", str(tmp_path / "nope.clf")])
    assert result.exit_code != 0


def test_short_intel_replay_stays_close_to_the_reference_trajectory(datasets):
    from slamcore.engine import build_engine
    from slamcore.engine.replay import replay_log
    from slamcore.geometry import between
    from slamcore.io.carmen import read_log

    log = datasets / "intel" / "intel-910-rawodom.clf"
    engine = build_engine(EngineConfig().with_overrides({"filter": {"particles": 5}}), seed=1)
    replay_log(engine, log, max_scans=150)
    estimate = engine.trajectory()[:, 1:]
    # GMapping's corrected poses, used here only to judge the result (never as input)
    reference = np.array(
        [r.logged_pose.as_array() for r in read_log(log) if r.kind == "laser"][:150]
    )
    odometry = np.array([r.odom_pose.as_array() for r in read_log(log) if r.kind == "laser"][:150])

    def step_error(poses):
        error = between(between(poses[:-1], poses[1:]), between(reference[:-1], reference[1:]))
        return np.hypot(error[:, 0], error[:, 1]), np.abs(error[:, 2])

    trans, rot = step_error(estimate)
    odom_trans, odom_rot = step_error(odometry)
    assert trans.mean() < 0.04 and rot.mean() < 0.01
    assert trans.mean() < 0.7 * odom_trans.mean()
    assert rot.mean() < 0.7 * odom_rot.mean()
