"""Acapulco reports "no return" as about 51.15 m: the engine must not map it (issue 17)."""

import numpy as np
import pytest

from slamcore.io.carmen import read_log
from tests.real_log_replay import drifted_replay

ACAPULCO = "radish-more/acapulco-corrected.log.gz"


def test_acapulco_reader_infers_the_51_m_code_and_the_stuck_last_beam(datasets):
    reader = read_log(datasets / ACAPULCO)
    scan = next(rec.message for rec in reader if rec.kind == "laser")
    assert scan.range_max == pytest.approx(51.14)
    assert reader.laser_model.stuck_beams == (180,)
    assert np.isnan(scan.ranges[180])


@pytest.mark.slow
def test_acapulco_maps_without_phantom_walls_on_drifted_odometry(datasets, tmp_path):
    engine, rmse = drifted_replay(datasets, ACAPULCO, tmp_path, drift_seed=3, particles=10)
    trajectory = engine.trajectory()
    # 35 m when the 51 m code was mapped as walls; about 0.1 m with 30 particles
    assert rmse < 0.5
    grid = engine.occupancy_grid()
    rows, cols = np.nonzero(grid.probabilities() > 0.65)
    xy = np.column_stack((cols, rows)) * grid.resolution + np.asarray(grid.origin)
    nearest = np.min(
        np.hypot(
            xy[:, None, 0] - trajectory[None, ::20, 1], xy[:, None, 1] - trajectory[None, ::20, 2]
        ),
        axis=1,
    )
    assert np.quantile(nearest, 0.99) < 45.0  # no ring of walls 51 m around the poses
