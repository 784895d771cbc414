"""Edmonton declares a 10 m laser but returns reach 43 m: the engine must use them (issue 17)."""

import numpy as np
import pytest

from slamcore.io.carmen import read_log
from tests.real_log_replay import drifted_replay

EDMONTON = "radish-more/edmonton-corrected.log.gz"


def test_edmonton_reader_sets_the_declared_10_m_aside_for_the_51_m_code(datasets):
    reader = read_log(datasets / EDMONTON)
    scan = next(rec.message for rec in reader if rec.kind == "laser")
    assert reader.params["robot_front_laser_max"] == "10"
    assert scan.range_max == pytest.approx(51.10)
    assert any("usage limit" in note for note in reader.laser_model.notes)


@pytest.mark.slow
def test_edmonton_maps_square_on_drifted_odometry(datasets, tmp_path):
    engine, rmse = drifted_replay(datasets, EDMONTON, tmp_path, drift_seed=4, particles=10)
    # 0.19 m; 0.78 m here (3.3 m with 30 particles and seed 1, a wing turned by 29 degrees)
    # when the readings beyond the declared 10 m were taken for no return
    assert rmse < 0.5
    assert np.isfinite(engine.trajectory()[:, 1:]).all()
