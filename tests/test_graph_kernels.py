"""The loop-closure kernels against slow, obvious numpy references."""

from __future__ import annotations

import numpy as np

from slamcore.graph._kernels import (
    branch_and_bound,
    distance_residuals,
    see_through,
    trace_rays,
)
from slamcore.graph.submap import Submap, SubmapBuilder


def _random_submap(seed: int, shape=(40, 50)) -> Submap:
    rng = np.random.default_rng(seed)
    distance = rng.integers(0, 256, size=shape).astype(np.uint8)
    observed = rng.random(shape) > 0.2
    return Submap(
        index=0,
        anchor_node=0,
        node_ids=np.array([0]),
        node_offsets=np.zeros((1, 3)),
        origin=np.array([-1.0, -2.0]),
        resolution=0.05,
        distance=distance,
        observed_bits=np.packbits(observed.ravel()),
    )


def test_precomputation_stack_holds_block_maxima_and_minima():
    submap = _random_submap(0)
    likelihood, known = submap.precomputation_stack(sigma=0.1, levels=4)
    pad = 8
    fine = np.zeros(likelihood.shape[1:], dtype=np.int64)
    fine_known = np.zeros(likelihood.shape[1:], dtype=np.int64)
    observed = submap.observed()
    fine[pad:, pad:] = np.where(observed, submap.likelihood(0.1), 0)
    fine_known[pad:, pad:] = observed
    height, width = fine.shape
    for h in range(4):
        size = 1 << h
        for y in range(0, height, 7):
            for x in range(0, width, 5):
                block = fine[y : y + size, x : x + size]
                block_known = fine_known[y : y + size, x : x + size]
                full = block.shape == (size, size)
                assert likelihood[h, y, x] == block.max()
                assert known[h, y, x] == (block_known.min() if full else 0)


def _brute_force_best(likelihood, known, cells_x, cells_y, n_x, n_y, min_known):
    """Score every (angle, offset) at level 0; return the best as branch_and_bound does."""
    best = (-1.0, 0.0, 0.0, 0.0)
    height, width = likelihood.shape[1:]
    for a in range(cells_x.shape[0]):
        for ox in range(n_x):
            for oy in range(n_y):
                cx, cy = cells_x[a] + ox, cells_y[a] + oy
                inside = (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
                total = likelihood[0, cy[inside], cx[inside]].astype(np.int64).sum()
                n_known = known[0, cy[inside], cx[inside]].astype(np.int64).sum()
                if n_known < min_known:
                    continue
                score = min(1.0, total / (255.0 * max(n_known, min_known, 1)))
                if score > best[3]:
                    best = (a, ox, oy, score)
    return best


def test_branch_and_bound_finds_the_brute_force_optimum():
    submap = _random_submap(1, shape=(30, 30))
    likelihood, known = submap.precomputation_stack(sigma=0.3, levels=4)
    rng = np.random.default_rng(2)
    n_angles, n_points = 3, 25
    cells_x = rng.integers(0, 30, size=(n_angles, n_points)).astype(np.int64)
    cells_y = rng.integers(0, 30, size=(n_angles, n_points)).astype(np.int64)
    none = np.array([0, 0, -1], dtype=np.int64)
    best = branch_and_bound(likelihood, known, cells_x, cells_y, 11, 9, 0.0, 10, none)
    expected = _brute_force_best(likelihood, known, cells_x, cells_y, 11, 9, 10)
    assert best[3] == np.float64(expected[3])
    # the optimum is unique with random data; with ties any of them would do
    assert tuple(best[:3].astype(int)) == tuple(int(v) for v in expected[:3])


def test_branch_and_bound_exclusion_finds_the_best_distinct_peak():
    likelihood = np.zeros((3, 40, 40), dtype=np.uint8)
    known = np.ones((3, 40, 40), dtype=np.uint8)
    likelihood[0, 10, 10] = 255  # the best peak
    likelihood[0, 10, 30] = 200  # a weaker, distinct one
    likelihood[0, 10, 11] = 250  # next to the best: not distinct
    for h in (1, 2):
        s = 1 << (h - 1)
        prev = likelihood[h - 1].astype(np.int64)
        shifted = np.zeros_like(prev)
        shifted[:, :-s] = prev[:, s:]
        level = np.maximum(prev, shifted)
        shifted = np.zeros_like(level)
        shifted[:-s] = level[s:]
        likelihood[h] = np.maximum(level, shifted)
    cells = np.zeros((1, 1), dtype=np.int64)
    none = np.array([0, 0, -1], dtype=np.int64)
    best = branch_and_bound(likelihood, known, cells, cells, 40, 40, 0.0, 1, none)
    assert tuple(best[:3]) == (0, 10, 10) and best[3] == 1.0
    exclusion = np.array([10, 10, 3], dtype=np.int64)
    second = branch_and_bound(likelihood, known, cells, cells, 40, 40, 0.0, 1, exclusion)
    assert tuple(second[:3]) == (0, 30, 10)
    assert second[3] == np.float64(200 / 255)
    nothing = branch_and_bound(likelihood, known, cells, cells, 40, 40, 0.99, 1, exclusion)
    assert nothing[0] == -1


def test_trace_rays_marks_the_sampled_cells():
    rng = np.random.default_rng(3)
    starts = rng.uniform(-2, 22, size=(30, 2))
    ends = rng.uniform(-2, 22, size=(30, 2))
    observed = np.zeros((20, 20), dtype=np.uint8)
    trace_rays(observed, starts, ends, 2.0)
    expected = np.zeros((20, 20), dtype=np.uint8)
    for start, end in zip(starts, ends, strict=True):
        n = int(np.ceil(np.hypot(*(end - start)) * 2.0)) + 1
        t = np.linspace(0.0, 1.0, n)
        cells = np.floor(start + t[:, None] * (end - start)).astype(int)
        inside = np.all((cells >= 0) & (cells < 20), axis=1)
        expected[cells[inside, 1], cells[inside, 0]] = 1
    np.testing.assert_array_equal(observed, expected)


def test_distance_residuals_interpolate_bilinearly_with_exact_gradients():
    rng = np.random.default_rng(4)
    distance = rng.uniform(0.0, 1.0, size=(30, 40)).astype(np.float32)
    origin, resolution = np.array([-1.0, 0.5]), 0.1
    points = rng.uniform(-0.8, 0.8, size=(50, 2))
    pose = np.array([0.9, 1.8, 0.4])
    residuals, jacobian = distance_residuals(
        distance, origin[0], origin[1], resolution, points, pose
    )
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = pose[:2] + points @ np.array([[c, s], [-s, c]])
    g = (world - origin) / resolution - 0.5
    x0, y0 = np.floor(g).astype(int).T
    fx, fy = (g - np.floor(g)).T
    d = distance.astype(np.float64)
    expected = (d[y0, x0] * (1 - fx) + d[y0, x0 + 1] * fx) * (1 - fy) + (
        d[y0 + 1, x0] * (1 - fx) + d[y0 + 1, x0 + 1] * fx
    ) * fy
    np.testing.assert_allclose(residuals, expected, rtol=1e-6)
    step = 1e-7
    for k in range(3):
        delta = np.zeros(3)
        delta[k] = step
        plus, _ = distance_residuals(
            distance, origin[0], origin[1], resolution, points, pose + delta
        )
        np.testing.assert_allclose(jacobian[:, k], (plus - residuals) / step, rtol=1e-3, atol=1e-3)
    outside, _ = distance_residuals(
        distance, origin[0], origin[1], resolution, np.array([[50.0, 0.0]]), pose
    )
    assert np.isnan(outside[0])


def test_see_through_flags_beams_that_cross_a_wall():
    # a wall along x = 1.0 m between y = -1 and 1 in a submap built from one scan
    builder = SubmapBuilder(0, 0, np.zeros(3), 0.05)
    wall = np.column_stack((np.full(41, 1.0), np.linspace(-1.0, 1.0, 41)))
    builder.insert(0, np.zeros(3), wall)
    submap = builder.finish()
    beams = np.array([[0.8, 0.0], [2.0, 0.0], [2.0, 0.5], [0.5, 0.9], [1.02, 0.0]])
    crossed = see_through(
        submap.distance, submap.origin[0], submap.origin[1], 0.05, beams, np.zeros(3), 0.3, 4
    )
    np.testing.assert_array_equal(crossed, [False, True, True, False, False])


def test_a_beam_grazing_a_wall_before_its_end_does_not_see_through():
    # a corridor wall along y = 1.25 m; a far beam ends on it at 10 m, 7 degrees off the wall
    builder = SubmapBuilder(0, 0, np.zeros(3), 0.05)
    wall = np.column_stack((np.linspace(0.0, 12.0, 241), np.full(241, 1.25)))
    builder.insert(0, np.zeros(3), wall)
    submap = builder.finish()
    grazing = np.array([[10.0, 1.25]])
    across = np.array([[1.0, 3.0]])  # through the wall into the space beyond it
    args = (submap.distance, submap.origin[0], submap.origin[1], 0.05)
    assert not see_through(*args, grazing, np.zeros(3), 0.3, 4)[0]
    assert see_through(*args, across, np.zeros(3), 0.3, 4)[0]


def test_see_through_matches_a_numpy_reference_on_random_beams():
    rng = np.random.default_rng(5)
    distance = rng.integers(0, 40, size=(60, 70)).astype(np.uint8)
    origin, resolution = np.array([-1.5, -1.0]), 0.05
    pose = np.array([0.2, 0.3, 0.7])
    beams = rng.uniform(-1.5, 1.5, size=(40, 2))
    margin, wall_steps = 0.2, 4
    crossed = see_through(distance, origin[0], origin[1], resolution, beams, pose, margin, 4)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    start = (pose[:2] - origin) / resolution
    expected = np.zeros(40, dtype=bool)
    for k, beam in enumerate(beams):
        length = np.hypot(*beam) - margin
        if length <= 0.0:
            continue
        end = pose[:2] + np.array([c * beam[0] - s * beam[1], s * beam[0] + c * beam[1]])
        delta = ((end - origin) / resolution - start) * length / (length + margin)
        n = int(np.ceil(np.hypot(*delta) * 2.0)) + 1
        t = np.linspace(0.0, 1.0, n)
        cells = np.floor(start + t[:, None] * delta).astype(int)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < 70) & (cells[:, 1] >= 0) & (cells[:, 1] < 60)
        values = distance[cells[inside, 1], cells[inside, 0]]
        walls = np.flatnonzero(values <= wall_steps)
        # through a wall and out clear of it beyond
        expected[k] = walls.size > 0 and np.any(values[walls[0] :] > 4 * wall_steps)
    np.testing.assert_array_equal(crossed, expected)
    assert 0 < crossed.sum() < 40
