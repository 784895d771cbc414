"""Adaptive particle swarm refinement (improved Gmapping with EKF and APSO, eqs. 15-17)."""

import numpy as np

from slamcore.engine.apso import apso_refine, inertia_schedule
from slamcore.engine.config import ApsoOptions


def _peak_fitness(poses: np.ndarray) -> np.ndarray:
    target = np.array([0.1, -0.05, 0.02])
    scale = np.array([0.05, 0.05, 0.02])
    return np.exp(-0.5 * np.sum(((poses - target) / scale) ** 2, axis=1))


def test_inertia_falls_linearly_from_max_to_min():
    settings = ApsoOptions(iterations=5, inertia_max=0.9, inertia_min=0.4)
    np.testing.assert_allclose(inertia_schedule(settings), [0.9, 0.8, 0.7, 0.6, 0.5])


def test_apso_raises_the_best_fitness_and_never_lowers_any_particle():
    rng = np.random.default_rng(7)
    start = rng.normal(0.0, 0.05, size=(30, 3))
    before = _peak_fitness(start)
    result = apso_refine(start, _peak_fitness, rng, ApsoOptions(iterations=10))
    assert result.fitness.max() > before.max()
    assert np.all(result.fitness >= before - 1e-12)
    assert np.all(np.diff(result.best_history) >= 0.0)
    np.testing.assert_allclose(_peak_fitness(result.poses), result.fitness)


def test_apso_steps_are_clamped():
    rng = np.random.default_rng(0)
    start = np.zeros((5, 3))
    settings = ApsoOptions(iterations=1, max_step_xy=0.01, max_step_theta=0.005)
    result = apso_refine(start, _peak_fitness, rng, settings)
    assert np.all(np.abs(result.poses[:, :2]) <= 0.01 + 1e-12)
    assert np.all(np.abs(result.poses[:, 2]) <= 0.005 + 1e-12)


def test_a_move_must_beat_min_gain_to_become_a_personal_best():
    rng = np.random.default_rng(4)
    poses = rng.normal(0.0, 0.05, size=(12, 3))
    flat = ApsoOptions(iterations=6, min_gain=1e9)  # nothing can beat this margin
    result = apso_refine(poses, _peak_fitness, rng, flat)
    np.testing.assert_array_equal(result.poses, poses)
    assert np.all(np.diff(result.best_history) == 0.0)
