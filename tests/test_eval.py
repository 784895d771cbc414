"""Evaluation: relations metric, ATE/RPE with evo statistics, SE(2) alignment, map error, EDT."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rich.console import Console

from slamcore.eval import ErrorStats, align_se2, associate, ate, map_error, rpe, score_relations
from slamcore.eval._kernels import squared_distance_transform
from slamcore.eval.map_error import wall_surface
from slamcore.eval.relations import load_relations, match_timestamps
from slamcore.eval.report import map_error_table, relations_table, trajectory_table
from slamcore.geometry import between, compose
from slamcore.io.carmen import log_trajectory


def _random_trajectory(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = np.zeros((n, 3))
    for k in range(1, n):
        poses[k] = compose(
            poses[k - 1], [rng.uniform(0, 0.5), rng.normal(0, 0.05), rng.normal(0, 0.2)]
        )
    return np.column_stack((np.arange(n) * 0.5 + 100.0, poses))


def _relations_of(trajectory: np.ndarray, pairs: list[tuple[int, int]]) -> np.ndarray:
    rows = []
    for i, j in pairs:
        d = between(trajectory[i, 1:], trajectory[j, 1:])
        rows.append([trajectory[i, 0], trajectory[j, 0], d[0], d[1], d[2]])
    return np.array(rows)


# -- relations ----------------------------------------------------------------------------------


def test_true_trajectory_scores_zero_on_its_own_relations():
    trajectory = _random_trajectory(40)
    relations = _relations_of(trajectory, [(0, 5), (3, 4), (10, 39)])
    result = score_relations(trajectory, relations)
    assert result.n_matched == 3 and result.n_total == 3
    assert result.trans_mean == pytest.approx(0.0, abs=1e-12)
    assert result.rot_mean_deg == pytest.approx(0.0, abs=1e-9)


def test_relation_error_is_translation_and_angle_of_the_residual_motion():
    trajectory = np.array([[0.0, 0, 0, 0], [1.0, 1.0, 0, 0], [2.0, 2.0, 0, 0]])
    # truth says: 1.2 m forward and a 10 degree turn; estimate moved 1 m and did not turn
    relations = np.array([[0.0, 1.0, 1.2, 0.0, math.radians(10)], [1.0, 2.0, 1.0, 0.0, 0.0]])
    result = score_relations(trajectory, relations)
    assert result.trans_errors.tolist() == pytest.approx([0.2, 0.0])
    assert result.rot_errors_deg.tolist() == pytest.approx([10.0, 0.0])
    assert result.trans_mean == pytest.approx(0.1) and result.trans_std == pytest.approx(0.1)
    assert result.trans_sq_mean == pytest.approx(0.02) and result.trans_sq_std == pytest.approx(
        0.02
    )
    assert result.rot_mean_deg == pytest.approx(5.0) and result.rot_sq_mean == pytest.approx(50.0)


def test_relations_match_with_offset_and_tolerance_only():
    trajectory = _random_trajectory(10)
    relations = _relations_of(trajectory, [(0, 1), (2, 3)])
    shifted = relations.copy()
    shifted[:, :2] += 50.0 + np.array([[0.05, -0.05], [0.2, 0.0]])
    assert score_relations(trajectory, shifted, offset=50.0).n_matched == 0
    loose = score_relations(trajectory, shifted, offset=50.0, tolerance=0.1)
    assert loose.n_matched == 1 and loose.n_total == 2
    assert score_relations(trajectory, shifted, offset=50.0, tolerance=0.25).n_matched == 2


def test_unsorted_trajectory_is_scored_like_a_sorted_one():
    trajectory = _random_trajectory(20)
    relations = _relations_of(trajectory, [(1, 7), (4, 19)])
    shuffled = trajectory[np.random.default_rng(2).permutation(20)]
    assert score_relations(shuffled, relations).trans_errors == pytest.approx(
        score_relations(trajectory, relations).trans_errors
    )


def test_no_matching_relation_gives_nan_statistics():
    result = score_relations(_random_trajectory(5), np.array([[0.0, 1.0, 0, 0, 0]]))
    assert result.n_matched == 0 and math.isnan(result.trans_mean)


def test_match_timestamps_picks_nearest_within_tolerance():
    times = np.array([0.0, 1.0, 2.0])
    assert match_timestamps(times, np.array([0.4, 0.6, 2.05, -1.0]), 0.45).tolist() == [0, 1, 2, -1]
    assert match_timestamps(np.zeros(0), np.array([1.0]), 1.0).tolist() == [-1]


def test_relations_file_errors_name_the_line(tmp_path):
    path = tmp_path / "r.relations"
    path.write_text("1 2 0 0 0 0 0 0\n1 2 3\n")
    with pytest.raises(ValueError, match=r"r.relations:2: expected 8 fields"):
        load_relations(path)


def test_intel_gmapping_poses_and_raw_odometry_score_as_published(datasets):
    log, relations = datasets / "intel/intel-910-rawodom.clf", datasets / "intel/intel.relations"
    logged, odom = log_trajectory(log, "logged"), log_trajectory(log, "odom")
    exact = score_relations(logged, relations)
    assert exact.n_matched == 90 and exact.n_total == 2984  # stamps equal to the microsecond
    assert exact.trans_mean == pytest.approx(0.0363, abs=5e-4)
    # the dataset README's 97 relations are the ones whose stamps agree within 1 ms
    within_1ms = score_relations(logged, relations, tolerance=0.001)
    assert within_1ms.n_matched == 97
    assert within_1ms.trans_mean == pytest.approx(0.036, abs=5e-4)
    assert within_1ms.trans_std == pytest.approx(0.026, abs=5e-4)
    raw = score_relations(odom, relations, tolerance=0.001)
    assert raw.n_matched == 97 and raw.trans_mean == pytest.approx(3.25, abs=5e-3)


def test_fr079_gmapping_poses_score_as_published(datasets):
    trajectory = log_trajectory(datasets / "fr079/fr079-corrected.log")
    result = score_relations(
        trajectory, datasets / "fr079/fr079.relations", offset=1211.40, tolerance=0.12
    )
    assert (result.n_matched, result.n_total) == (1669, 1685)
    assert result.trans_mean == pytest.approx(0.058, abs=5e-4)
    assert result.trans_std == pytest.approx(0.042, abs=5e-4)


# -- ATE / RPE -----------------------------------------------------------------------------------


def test_error_stats_match_evo_definitions():
    stats = ErrorStats.of(np.array([3.0, 4.0, 0.0, 1.0]))
    assert (stats.max, stats.min, stats.mean, stats.median) == (4.0, 0.0, 2.0, 2.0)
    assert stats.sse == 26.0 and stats.rmse == pytest.approx(math.sqrt(26 / 4))
    assert stats.std == pytest.approx(np.std([3.0, 4.0, 0.0, 1.0]))
    empty = ErrorStats.of(np.zeros(0))
    assert empty.n == 0 and math.isnan(empty.rmse)


def test_alignment_recovers_a_rigid_transform_exactly():
    reference = _random_trajectory(30, seed=4)
    transform = np.array([3.0, -2.0, 0.8])
    moved = reference.copy()
    moved[:, 1:] = compose(transform[None, :], reference[:, 1:])
    stats = ate(moved, reference, align=True)
    assert stats.rmse == pytest.approx(0.0, abs=1e-9)
    assert stats.rotation_deg.max == pytest.approx(0.0, abs=1e-6)
    inverse = stats.alignment
    assert compose(inverse.as_array(), transform) == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    unaligned = ate(moved, reference, align=False)
    assert unaligned.rmse > 1.0 and unaligned.alignment is None


def test_align_se2_matches_a_brute_force_search():
    rng = np.random.default_rng(9)
    source = rng.normal(size=(25, 2))
    target = (
        source @ np.array([[0.6, -0.8], [0.8, 0.6]]).T + [1.0, 2.0] + rng.normal(0, 0.1, (25, 2))
    )
    best = align_se2(source, target)

    grid = np.linspace(-math.pi, math.pi, 20001)
    c, s = np.cos(grid)[:, None], np.sin(grid)[:, None]
    rotated_x = c * source[:, 0] - s * source[:, 1]
    rotated_y = s * source[:, 0] + c * source[:, 1]
    # best translation for each rotation: match the centroids
    dx = rotated_x - rotated_x.mean(axis=1, keepdims=True) - (target[:, 0] - target[:, 0].mean())
    dy = rotated_y - rotated_y.mean(axis=1, keepdims=True) - (target[:, 1] - target[:, 1].mean())
    brute = grid[np.argmin(np.sum(dx**2 + dy**2, axis=1))]
    assert best.theta == pytest.approx(brute, abs=1e-3)


def test_ate_with_a_known_offset_and_time_association():
    reference = _random_trajectory(20)
    estimate = reference.copy()
    estimate[:, 0] += 0.01  # within max_dt
    estimate[:, 1] += 0.3
    stats = ate(estimate, reference, align=False, max_dt=0.02)
    assert stats.n_matched == 20 and stats.mean == pytest.approx(0.3)
    assert ate(estimate, reference, align=False, max_dt=0.005).n_matched == 0


def test_associate_uses_each_reference_pose_once():
    estimate = np.array([[0.0, 0, 0, 0], [0.01, 0, 0, 0], [1.0, 0, 0, 0]])
    reference = np.array([[0.008, 0, 0, 0], [1.0, 0, 0, 0]])
    i_est, i_ref = associate(estimate, reference, 0.02)
    assert i_est.tolist() == [1, 2] and i_ref.tolist() == [0, 1]


def test_rpe_sees_local_drift_but_not_a_global_offset():
    reference = _random_trajectory(30)
    offset = reference.copy()
    offset[:, 1:] = compose(np.array([5.0, 5.0, 1.0])[None, :], reference[:, 1:])
    assert rpe(offset, reference).rmse == pytest.approx(0.0, abs=1e-9)
    assert rpe(offset, reference, delta=5).n_matched == 25
    with pytest.raises(ValueError, match="delta"):
        rpe(offset, reference, delta=0)


def test_trajectory_inputs_are_checked():
    with pytest.raises(ValueError, match="shape"):
        ate(np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="non-finite"):
        ate(np.array([[0, np.nan, 0, 0]]), np.zeros((1, 4)))


# -- distance transform and map error ----------------------------------------------------------


def _brute_force_sq_edt(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return np.full(mask.shape, np.inf)
    r, c = np.mgrid[0 : mask.shape[0], 0 : mask.shape[1]]
    return np.min((r[..., None] - rows) ** 2 + (c[..., None] - cols) ** 2, axis=-1).astype(float)


@pytest.mark.parametrize("seed", range(12))
def test_distance_transform_kernel_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    shape = tuple(rng.integers(1, 25, 2))
    mask = rng.random(shape) < rng.choice([0.0, 0.02, 0.2, 0.9])
    assert np.array_equal(
        squared_distance_transform(np.ascontiguousarray(mask)), _brute_force_sq_edt(mask)
    )


def test_distance_transform_of_one_cell_and_full_grid():
    one = np.zeros((1, 1), dtype=bool)
    assert np.isinf(squared_distance_transform(one)).all()
    assert squared_distance_transform(~one).tolist() == [[0.0]]
    full = np.ones((4, 5), dtype=bool)
    assert not squared_distance_transform(full).any()


def _room(size: int = 60) -> np.ndarray:
    walls = np.zeros((size, size), dtype=bool)
    walls[10, 10:50] = walls[49, 10:50] = True
    walls[10:50, 10] = walls[10:50, 49] = True
    return walls


def test_perfect_map_has_zero_error_and_full_coverage():
    walls = _room()
    result = map_error(walls, 0.05, (0.0, 0.0), walls, 0.05, (0.0, 0.0))
    assert result.mean == 0.0 and result.p95 == 0.0 and result.coverage == 1.0
    assert result.n_occupied == int(walls.sum())


def test_shifted_map_error_equals_the_shift():
    wall = np.zeros((40, 40), dtype=bool)
    wall[5:35, 20] = True
    shifted = np.roll(wall, 3, axis=1)  # 3 cells = 0.15 m in x
    result = map_error(shifted, 0.05, (0.0, 0.0), wall, 0.05, (0.0, 0.0))
    assert result.mean == pytest.approx(0.15) and result.max == pytest.approx(0.15)
    assert result.coverage == 0.0  # 0.15 m is beyond the default tolerance of 0.10 m
    near = map_error(np.roll(wall, 1, axis=1), 0.05, (0.0, 0.0), wall, 0.05, (0.0, 0.0))
    assert near.median == pytest.approx(0.05) and near.coverage == 1.0


def test_map_error_handles_other_resolution_origin_and_outside_cells():
    walls = _room()
    coarse = walls.reshape(30, 2, 30, 2).any(axis=(1, 3))  # 0.10 m cells
    result = map_error(coarse, 0.10, (0.0, 0.0), walls, 0.05, (0.0, 0.0))
    assert result.max <= 0.05 + 1e-9  # quantised to one cell of the true map at most
    far = np.zeros((5, 5), dtype=bool)
    far[2, 2] = True
    outside = map_error(far, 0.05, (100.0, 100.0), walls, 0.05, (0.0, 0.0))
    assert outside.mean > 100.0


def test_half_mapped_walls_give_half_coverage_and_empty_maps_are_nan():
    walls = _room()
    half = walls.copy()
    half[:, 30:] = False
    result = map_error(half, 0.05, (0.0, 0.0), walls, 0.05, (0.0, 0.0), coverage_tolerance=0.0)
    assert result.coverage == pytest.approx(
        np.sum(wall_surface(walls)[:, :30]) / np.sum(wall_surface(walls))
    )
    empty = map_error(np.zeros_like(walls), 0.05, (0, 0), walls, 0.05, (0, 0))
    assert empty.n_occupied == 0 and math.isnan(empty.mean) and empty.coverage == 0.0


def test_wall_surface_excludes_the_inside_of_thick_walls():
    thick = np.zeros((7, 7), dtype=bool)
    thick[1:6, 1:6] = True
    surface = wall_surface(thick)
    assert surface.sum() == 16 and not surface[3, 3]


def test_report_tables_render(datasets=None):
    console = Console(record=True, width=120)
    trajectory = _random_trajectory(10)
    console.print(relations_table(score_relations(trajectory, _relations_of(trajectory, [(0, 1)]))))
    console.print(trajectory_table(ate(trajectory, trajectory)))
    console.print(map_error_table(map_error(_room(), 0.05, (0, 0), _room(), 0.05, (0, 0))))
    text = console.export_text()
    assert "translational [m]" in text and "rmse" in text and "100.0 %" in text
