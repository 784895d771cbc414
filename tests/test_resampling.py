"""Adaptive resampling: N_eff, systematic resampling statistics, the strategy by name."""

from __future__ import annotations

import numpy as np
import pytest

from slamcore.engine.build import make_resampler
from slamcore.engine.particles import ParticleSet, TrajectoryTree
from slamcore.engine.resampling import (
    SystematicResampler,
    n_effective,
    normalize_log_weights,
    systematic_resample,
)


def test_n_effective_of_uniform_weights_is_the_particle_count():
    assert n_effective(np.full(30, 1 / 30)) == pytest.approx(30.0)


def test_n_effective_of_one_heavy_particle_is_one():
    w = np.zeros(30)
    w[4] = 1.0
    assert n_effective(w) == pytest.approx(1.0)


def test_n_effective_is_inverse_sum_of_squares_of_normalized_weights():
    w = np.array([3.0, 1.0, 1.0, 5.0])
    p = w / w.sum()
    assert n_effective(w) == pytest.approx(1.0 / np.sum(p**2))


def test_normalize_log_weights_handles_huge_and_non_finite_values():
    w = normalize_log_weights(np.array([-1e6, -1e6 + np.log(3.0), -np.inf, np.nan]))
    np.testing.assert_allclose(w, [0.25, 0.75, 0.0, 0.0])
    np.testing.assert_allclose(normalize_log_weights(np.full(4, -np.inf)), 0.25)


@pytest.mark.parametrize("seed", range(20))
def test_systematic_resampling_copies_each_particle_within_one_of_n_times_weight(seed):
    rng = np.random.default_rng(seed)
    weights = rng.random(30) ** 3
    weights /= weights.sum()
    parents = systematic_resample(weights, rng)
    counts = np.bincount(parents, minlength=30)
    assert counts.sum() == 30
    assert np.all(np.abs(counts - 30 * weights) < 1.0 + 1e-9)


def test_systematic_resampling_keeps_every_particle_of_uniform_weights():
    parents = systematic_resample(np.full(8, 1 / 8), np.random.default_rng(0))
    np.testing.assert_array_equal(parents, np.arange(8))


def test_systematic_resampling_of_one_particle_returns_it():
    parents = systematic_resample(np.array([1.0]), np.random.default_rng(0))
    np.testing.assert_array_equal(parents, [0])


def test_make_resampler_knows_the_three_strategies_and_rejects_unknown_names():
    assert isinstance(make_resampler("systematic"), SystematicResampler)
    assert make_resampler("truncated").variant == "corrected"
    assert make_resampler("truncated_faithful").variant == "faithful"
    with pytest.raises(ValueError, match="unknown strategy"):
        make_resampler("nope")


def test_resampling_copies_poses_and_tree_nodes_and_resets_weights():
    particles = ParticleSet(3)
    particles.poses = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    particles.record(step=0)
    particles.log_weights = np.array([-5.0, 0.0, -1.0])
    particles.resample(np.array([1, 1, 2]))
    np.testing.assert_array_equal(particles.poses[:, 0], [1.0, 1.0, 2.0])
    assert particles.nodes[0] == particles.nodes[1]
    np.testing.assert_array_equal(particles.log_weights, 0.0)


def test_tree_path_reads_the_ancestry_of_a_particle():
    particles = ParticleSet(2)
    for step in range(5):
        particles.poses = np.array([[step, 0.0, 0.0], [step, 1.0, 0.0]])
        particles.record(step)
        if step == 2:
            particles.resample(np.array([1, 1]))  # both now descend from particle 1
    steps, poses = particles.path(0)
    np.testing.assert_array_equal(steps, np.arange(5))
    np.testing.assert_array_equal(poses[:3, 1], 1.0)


def test_tree_pruning_keeps_paths_and_drops_dead_branches():
    rng = np.random.default_rng(0)
    particles = ParticleSet(10)
    for step in range(60):
        particles.poses = rng.random((10, 3))
        particles.record(step)
        particles.resample(rng.integers(0, 10, 10))
    before = [particles.path(i)[1].copy() for i in range(10)]
    count_before = particles.tree.count
    particles.nodes = particles.tree.prune(particles.nodes)
    assert particles.tree.count < count_before
    for i in range(10):
        np.testing.assert_array_equal(particles.path(i)[1], before[i])


def test_trajectory_tree_kernels_match_a_python_reference():
    rng = np.random.default_rng(5)
    tree = TrajectoryTree(capacity=4)
    leaves = tree.add(np.full(3, -1), rng.random((3, 3)), 0)
    for step in range(1, 30):
        leaves = tree.add(leaves[rng.integers(0, 3, 3)], rng.random((3, 3)), step)
    for leaf in leaves:
        expected = []
        node = int(leaf)
        while node >= 0:
            expected.append(node)
            node = int(tree.parent[node])
        np.testing.assert_array_equal(tree.path(int(leaf)), expected[::-1])
