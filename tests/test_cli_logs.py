"""``slam info``, ``slam perturb`` and ``slam eval`` through the real typer app."""

from __future__ import annotations

import re

import numpy as np
import pytest
from typer.testing import CliRunner

from slamcore.cli import app
from slamcore.grid.mapio import save_ros_map_data
from slamcore.io.carmen import read_log
from slamcore.io.tum import write_tum

runner = CliRunner()


def _log(tmp_path, n: int = 5):
    lines = ["# test log\n", "PARAM robot_use_laser on h 0\n"]
    for k in range(n):
        ranges = " ".join(["2.0"] * 179 + ["81.91"])
        lines.append(f"ODOM {0.1 * k} 0 0 0 0 0 {k} h {k}\n")
        lines.append(f"FLASER 180 {ranges} {0.1 * k} 0 0 {0.1 * k} 0 0 {k} h {k}\n")
    path = tmp_path / "small.log"
    path.write_text("".join(lines))
    return path


def _run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def test_info_shows_counts_duration_beams_and_field_of_view(tmp_path):
    result = _run("info", _log(tmp_path))
    assert result.exit_code == 0, result.output
    text = result.output
    assert re.search(r"FLASER\s+│\s+5\b", text) and re.search(r"ODOM\s+│\s+5\b", text)
    assert "PARAM (not read)" in text and "duration 4.0 s" in text
    assert re.search(r"FLASER\s+│\s+180\s+│\s+179\s+│\s+-90\s+│\s+81.83", text)
    assert "5 (0.6 %)" in text  # one no-return beam per scan


def test_info_on_a_malformed_log_is_one_error_line_naming_the_line(tmp_path):
    path = _log(tmp_path)
    with path.open("a") as stream:
        stream.write("FLASER 180 1 2 3\n")
    result = _run("info", path)
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:")
    assert "small.log:13:" in lines[0] and "Traceback" not in result.output
    lenient = _run("info", path, "--lenient")
    assert lenient.exit_code == 0 and "1 malformed lines skipped" in lenient.output


def test_info_on_a_missing_file_is_a_clear_error(tmp_path):
    result = _run("info", tmp_path / "none.log")
    assert result.exit_code == 1 and "no such log file" in result.output


def test_perturb_writes_a_seeded_log_and_prints_its_parameters(tmp_path):
    source, out = _log(tmp_path, 20), tmp_path / "out.log"
    result = _run("perturb", source, "--out", out, "--seed", "3", "--heading-bias", "0.05")
    assert result.exit_code == 0, result.output
    assert "heading_bias = 0.05 rad/m" in result.output and "seed 3" in result.output
    header = out.read_text().splitlines()[:7]
    assert header[0] == "# slam perturb: odometry drift and noise added with seed 3"
    assert any("scale_error = 0.02" in line for line in header)
    before = [r.odom_pose for r in read_log(source) if r.kind == "laser"]
    after = [r.odom_pose for r in read_log(out) if r.kind == "laser"]
    assert before[0] == after[0] and before[-1] != after[-1]
    again = tmp_path / "again.log"
    _run("perturb", source, "--out", again, "--seed", "3", "--heading-bias", "0.05")
    assert again.read_text() == out.read_text()


def test_perturb_refuses_to_overwrite_the_input(tmp_path):
    source = _log(tmp_path)
    result = _run("perturb", source, "--out", source, "--seed", "1")
    assert result.exit_code == 1 and "overwrite" in result.output


def test_eval_scores_relations_and_ground_truth(tmp_path):
    log = _log(tmp_path, 10)
    relations = tmp_path / "r.relations"
    relations.write_text("0 1 0.1 0 0 0 0 0\n1 5 0.5 0 0 0 0 0\n")
    result = _run("eval", log, "--relations", relations)
    assert result.exit_code == 0, result.output
    assert "Relations metric" in result.output and "2 of 2 relations matched" in result.output
    gt = tmp_path / "gt.tum"
    write_tum(
        gt,
        np.column_stack((np.arange(10.0), np.arange(10) * 0.1 + 0.5, np.zeros(10), np.zeros(10))),
    )
    plain = _run("eval", log, "--gt", gt)
    assert plain.exit_code == 0 and re.search(r"mean\s+│\s+0.5000", plain.output)
    aligned = _run("eval", log, "--gt", gt, "--align")
    assert (
        re.search(r"rmse\s+│\s+0.0000", aligned.output) and "Relative pose error" in aligned.output
    )


def test_eval_errors_are_one_line(tmp_path):
    log = _log(tmp_path)
    assert "give --relations R or --gt GT" in _run("eval", log).output
    relations = tmp_path / "r.relations"
    relations.write_text("100 101 0 0 0 0 0 0\n")
    result = _run("eval", log, "--relations", relations)
    assert result.exit_code == 1 and "none of the 1 relations matched" in result.output
    assert "no such trajectory file" in _run("eval", tmp_path / "x.tum", "--gt", log).output


def test_eval_reproduces_the_intel_scores(datasets):
    log, relations = datasets / "intel/intel-910-rawodom.clf", datasets / "intel/intel.relations"
    logged = _run("eval", log, "--relations", relations, "--tol", "0.001")
    assert "97 of 2984 relations matched" in logged.output
    assert re.search(r"translational \[m\]\s+│\s+0.0360\s+│\s+0.0261", logged.output)
    raw = _run("eval", log, "--relations", relations, "--tol", "0.001", "--pose", "odom")
    assert re.search(r"translational \[m\]\s+│\s+3.2496", raw.output)


@pytest.mark.parametrize("pose", ["bogus"])
def test_eval_rejects_an_unknown_pose_choice(tmp_path, pose):
    result = _run("eval", _log(tmp_path), "--gt", _log(tmp_path), "--pose", pose)
    assert result.exit_code == 1 and "--pose must be" in result.output


def test_map_error_compares_two_ros_maps(tmp_path):
    truth = np.zeros((40, 40), dtype=np.int8)
    truth[5:35, 20] = 100
    estimate = np.roll(truth, 1, axis=1)
    estimate[estimate == 0] = -1  # unknown cells are not obstacles
    save_ros_map_data(truth, 0.05, (0.0, 0.0, 0.0), tmp_path / "true.yaml")
    save_ros_map_data(estimate, 0.05, (0.0, 0.0, 0.0), tmp_path / "est.yaml")
    result = _run("map-error", tmp_path / "est.yaml", tmp_path / "true.yaml")
    assert result.exit_code == 0, result.output
    assert re.search(r"mean distance to true wall \[m\]\s+│\s+0.0500", result.output)
    assert "100.0 %" in result.output
    missing = _run("map-error", tmp_path / "none.yaml", tmp_path / "true.yaml")
    assert missing.exit_code == 1 and missing.output.startswith("error:")


def test_info_on_the_aces_log_reports_its_50_m_no_return_value(datasets):
    result = _run("info", datasets / "aces/aces-corrected.log")
    assert result.exit_code == 0, result.output
    assert re.search(r"FLASER\s+│\s+180\s+│\s+179\s+│\s+-90\s+│\s+50\s+│\s+49.91", result.output)
    assert re.search(r"ODOM\s+│\s+7814\b.*│\s+440\s+│", result.output)  # 440 stamped 0
    assert "NEFF (not read)" in result.output


def test_info_reports_an_inferred_no_return_code_and_a_stuck_beam(tmp_path):
    rng = np.random.default_rng(0)
    ranges = rng.uniform(0.5, 40.0, size=(120, 181)).round(2)
    ranges[rng.random(ranges.shape) < 0.08] = 51.15
    ranges[:, 180] = 50.0
    lines = [
        f"FLASER 181 {' '.join(f'{r:.2f}' for r in row)} 0 0 0 0 0 0 {k}.0 h {k}.0\n"
        for k, row in enumerate(ranges)
    ]
    path = tmp_path / "quirky.log"
    path.write_text("".join(lines))
    result = _run("info", path)
    assert result.exit_code == 0, result.output
    assert re.search(r"no-return code\s+│\s+readings >= 51.15 m", result.output)
    assert "beam 180 reads 50.00 m" in result.output
    assert re.search(r"FLASER\s+│\s+181\s+│\s+180\s+│\s+-90\s+│\s+51.15", result.output)


def test_replay_scores_ate_against_a_carmen_log(tmp_path):
    result = _run("replay", _log(tmp_path), "--particles", "2", "--gt", _log(tmp_path))
    assert result.exit_code == 0, result.output
    assert "ATE after SE(2) alignment" in result.output
