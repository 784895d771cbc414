"""Inference of the scanner's no-return code, stuck beams and beam layout (issue 17)."""

import math

import numpy as np
import pytest

from slamcore.io.carmen import read_log
from slamcore.io.carmen_format import SICK_NO_RETURN_M
from slamcore.laser_model import LaserModelMonitor, beam_layout, infer_laser_model


def _scans(rng, n_scans=200, n_beams=181, code=None, code_share=0.08, stuck=None, far=40.0):
    """Rooms and halls: ranges spread from 0.5 m to ``far``; some beams get the code."""
    ranges = rng.uniform(0.5, far, size=(n_scans, n_beams)).round(2)
    if code is not None:
        hit = rng.random((n_scans, n_beams)) < code_share
        jitter = rng.random((n_scans, n_beams)) < 0.25
        ranges[hit] = code
        ranges[hit & jitter] = round(code - 0.01, 2)
    if stuck is not None:
        beam, value = stuck
        ranges[:, beam] = value
    return ranges


def test_a_no_return_code_below_the_sick_value_is_found_as_a_spike():
    ranges = _scans(np.random.default_rng(0), code=51.15)
    model = infer_laser_model(ranges)
    assert model.no_return_threshold == pytest.approx(51.14)
    assert model.no_return_value == pytest.approx(51.15)
    assert model.max_observed_range < 40.0


def test_the_sick_code_is_found_and_readings_spread_to_the_top_have_none():
    rng = np.random.default_rng(1)
    assert infer_laser_model(_scans(rng, code=81.83)).no_return_threshold == pytest.approx(81.82)
    assert infer_laser_model(_scans(rng)).no_return_threshold is None


def test_a_spike_with_real_returns_above_it_is_not_a_code():
    rng = np.random.default_rng(2)
    ranges = _scans(rng, code=25.0, far=60.0)  # 25.00 piles up, but returns go on to 60 m
    assert infer_laser_model(ranges).no_return_threshold is None


def test_a_beam_that_always_reads_one_value_is_stuck_and_not_taken_for_the_code():
    ranges = _scans(np.random.default_rng(3), code=51.15, stuck=(180, 50.0))
    model = infer_laser_model(ranges)
    assert model.stuck_beams == (180,) and model.stuck_values == (50.0,)
    assert model.no_return_threshold == pytest.approx(51.14)


def test_a_robot_standing_still_has_no_stuck_beams_and_no_code():
    scan = np.random.default_rng(4).uniform(0.5, 30.0, size=181).round(2)
    scan[:3] = 35.0  # a far wall that three beams see, scan after scan
    model = infer_laser_model(np.tile(scan, (300, 1)))
    assert model.stuck_beams == ()
    assert model.no_return_threshold is None


def test_empty_and_nan_scans_give_an_empty_model():
    assert infer_laser_model([]).beams == 0
    assert infer_laser_model([np.zeros(0)]).no_return_threshold is None
    model = infer_laser_model(np.full((30, 180), np.nan))
    assert model.no_return_threshold is None and model.max_observed_range == 0.0


@pytest.mark.parametrize(
    ("n_beams", "fov_deg", "inclusive", "source"),
    [
        (180, 180, False, "known"),
        (181, 180, True, "known"),
        (360, 180, False, "known"),
        (361, 180, True, "known"),
        (1081, 270, True, "known"),
        (97, 180, True, "assumed"),
    ],
)
def test_beam_layout_follows_carmen_and_common_scanners(n_beams, fov_deg, inclusive, source):
    angle_min, increment, found = beam_layout(n_beams)
    assert found == source
    assert angle_min == pytest.approx(-math.radians(fov_deg) / 2)
    last = angle_min + increment * (n_beams - 1)
    expected_last = math.radians(fov_deg) / 2 - (0 if inclusive else increment)
    assert last == pytest.approx(expected_last)


def test_monitor_warns_when_an_undeclared_code_piles_up():
    rng = np.random.default_rng(5)
    monitor = LaserModelMonitor(range_max=SICK_NO_RETURN_M, min_scans=50)
    for scan in _scans(rng, n_scans=49, code=51.15):
        monitor.observe(scan)
    assert monitor.warning() is None  # not enough scans yet
    for scan in _scans(rng, n_scans=20, code=51.15):
        monitor.observe(scan)
    message = monitor.warning()
    assert message is not None and "51.15" in message and "range_max" in message


def test_monitor_is_quiet_when_the_declared_range_max_covers_the_code():
    monitor = LaserModelMonitor(range_max=51.14, min_scans=10)
    for scan in _scans(np.random.default_rng(6), n_scans=60, code=51.15):
        monitor.observe(scan)
    assert monitor.warning() is None


def _flaser_line(ranges, t):
    values = " ".join(f"{r:.2f}" for r in ranges)
    return f"FLASER {len(ranges)} {values} 0 0 0 0 0 0 {t:.3f} host {t:.3f}\n"


def test_reader_takes_the_inferred_code_as_range_max_and_drops_stuck_beams(tmp_path):
    ranges = _scans(np.random.default_rng(7), code=51.15, stuck=(180, 50.0))
    path = tmp_path / "quirky.log"
    path.write_text("".join(_flaser_line(r, 1.0 + k) for k, r in enumerate(ranges)))
    reader = read_log(path)
    scans = [rec.message for rec in reader if rec.kind == "laser"]
    assert reader.laser_model is not None and reader.laser_model.stuck_beams == (180,)
    assert all(scan.range_max == pytest.approx(51.14) for scan in scans)
    assert all(np.isnan(scan.ranges[180]) for scan in scans)
    valid = np.concatenate([scan.ranges[scan.valid_mask()] for scan in scans])
    assert valid.max() <= 40.0  # no 51 m phantom walls left


def test_reader_keeps_the_sick_default_for_sick_logs(tmp_path):
    ranges = _scans(np.random.default_rng(8), n_beams=180, code=81.83, far=20.0)
    path = tmp_path / "sick.log"
    path.write_text("".join(_flaser_line(r, 1.0 + k) for k, r in enumerate(ranges)))
    scan = next(rec.message for rec in read_log(path) if rec.kind == "laser")
    assert scan.range_max == SICK_NO_RETURN_M
