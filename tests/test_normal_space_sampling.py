"""Normal-space subsampling keeps the few points that fix a corridor's long axis."""

from __future__ import annotations

import numpy as np
import pytest

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.intake import normal_space_subsample, subsample
from slamcore.engine.matcher import ScanMatcher
from slamcore.types import LaserSpec


def _corridor_scan(end_wall: float = 20.0, half_width: float = 1.25) -> np.ndarray:
    """End points (m, 2) of a 270-degree, 1/3-degree scan in a corridor closed at x = end."""
    angles = np.radians(np.arange(-135.0, 135.0, 1.0 / 3.0))
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        to_side = np.where(np.abs(s) > 1e-9, half_width / np.abs(s), np.inf)
        to_end = np.where(c > 1e-9, end_wall / c, np.inf)
    r = np.minimum(to_side, to_end)
    keep = r < 25.0
    return np.column_stack((r * c, r * s))[keep]


def test_the_end_wall_keeps_its_points_where_even_sampling_drops_them():
    points = _corridor_scan()
    on_end = np.abs(points[:, 0] - 20.0) < 1e-6
    assert 15 <= on_end.sum() <= 30
    even = subsample(points, 90)
    normal = normal_space_subsample(points, 90)
    assert normal.shape == (90, 2) and even.shape == (90, 2)
    assert np.sum(np.abs(even[:, 0] - 20.0) < 1e-6) <= 3
    assert np.sum(np.abs(normal[:, 0] - 20.0) < 1e-6) == on_end.sum()
    # Rows come out in beam order and are rows of the input.
    order = np.array([np.flatnonzero((points == row).all(axis=1))[0] for row in normal])
    assert np.all(np.diff(order) > 0)


def test_small_inputs_and_a_zero_limit_keep_every_point():
    points = _corridor_scan()
    assert normal_space_subsample(points, 0) is points
    few = points[:50]
    assert normal_space_subsample(few, 90) is few
    assert normal_space_subsample(points, len(points)).shape == points.shape


def test_a_scan_of_one_direction_is_sampled_evenly():
    wall = np.column_stack((np.linspace(-5.0, 5.0, 500), np.full(500, 2.0)))
    picked = normal_space_subsample(wall, 50)
    assert picked.shape == (50, 2)
    gaps = np.diff(picked[:, 0])
    assert gaps.max() < 2.5 * gaps.min()


def test_the_matcher_and_the_config_name_the_method():
    with pytest.raises(ValueError, match="sampling"):
        ScanMatcher(sampling="random")
    config = EngineConfig().with_overrides({"matcher": {"sampling": "normal_space"}})
    laser = LaserSpec(n_beams=811, angle_min=-2.356, angle_increment=0.00582, range_max=25.0)
    engine = build_engine(config, laser, seed=0)
    assert engine.proposal.matcher.sampling == "normal_space"
