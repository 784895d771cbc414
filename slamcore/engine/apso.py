"""Adaptive particle swarm optimization of particle poses (improved Gmapping with EKF + APSO).

Notes
-----
"Research on Improved 2D SLAM Algorithm based on Gmapping", eqs. (15)-(17):
``v <- w v + c1 r1 (p_best - x) + c2 r2 (g_best - x)``, ``x <- x + v``, and the inertia
``w_t = w_max - (w_max - w_min) t / T`` falls linearly over the ``T`` iterations. The fitness
is the scan-match score of each pose against the particle's own map. Velocities are clamped
per axis so that the swarm stays inside the proposal's support (a particle's map is only
consistent with poses near the one it was built from).

In a Rao-Blackwellized filter every particle carries its own map, so the global best pose
``g_best`` (particle ``j``'s pose in particle ``j``'s map) is not a point of particle ``i``'s
map frame: the social term pulls particle ``i`` towards a pose that means nothing to it. Along a
corridor the fitness is flat, so moves that raise it by noise-level amounts are accepted and the
swarm random-walks along the corridor axis. The corrected setting used by the ablation is
``c2 = 0`` (no social term) with ``min_gain > 0`` (a move must beat the noise of the score).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from slamcore.engine.config import ApsoOptions

__all__ = ["ApsoResult", "ApsoRefiner", "inertia_schedule", "apso_refine"]


@dataclass
class ApsoResult:
    poses: np.ndarray
    fitness: np.ndarray
    best_history: np.ndarray
    inertia: np.ndarray


def inertia_schedule(settings: ApsoOptions) -> np.ndarray:
    """Inertia ``w_t`` for ``t = 0..T-1`` (eq. 17)."""
    steps = np.arange(settings.iterations, dtype=np.float64)
    span = settings.inertia_max - settings.inertia_min
    return settings.inertia_max - span * steps / max(settings.iterations, 1)


def apso_refine(
    poses: np.ndarray,
    fitness: Callable[[np.ndarray], np.ndarray],
    rng: np.random.Generator,
    settings: ApsoOptions | None = None,
) -> ApsoResult:
    """Move ``poses`` (N, 3) as a swarm to raise ``fitness`` (N,) -> (N,), higher is better.

    Each particle ends at its personal best, so no particle's fitness can fall. The history of
    the global best fitness is returned (non-decreasing by construction). Lengths in m,
    angles in rad; ``settings`` defaults to :class:`ApsoOptions`' defaults (``enabled`` and
    ``at_resampling`` say where the engine runs the swarm, not how).
    """
    settings = settings or ApsoOptions()
    x = np.array(poses, dtype=np.float64, copy=True)
    n = x.shape[0]
    limit = np.array([settings.max_step_xy, settings.max_step_xy, settings.max_step_theta])
    spread = np.array(
        [settings.initial_spread_xy, settings.initial_spread_xy, settings.initial_spread_theta]
    )
    velocity = rng.normal(0.0, 1.0, size=(n, 3)) * spread
    personal_best = x.copy()
    personal_fitness = np.asarray(fitness(x), dtype=np.float64)
    best_index = int(np.argmax(personal_fitness))
    history = [personal_fitness[best_index]]
    inertia = inertia_schedule(settings)
    for w in inertia:
        r1 = rng.random((n, 3))
        r2 = rng.random((n, 3))
        global_best = personal_best[best_index]
        velocity = (
            w * velocity
            + settings.c1 * r1 * (personal_best - x)
            + settings.c2 * r2 * (global_best - x)
        )
        velocity = np.clip(velocity, -limit, limit)
        x = x + velocity
        x[:, 2] = (x[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        value = np.asarray(fitness(x), dtype=np.float64)
        improved = value > personal_fitness + settings.min_gain
        personal_best[improved] = x[improved]
        personal_fitness[improved] = value[improved]
        best_index = int(np.argmax(personal_fitness))
        history.append(personal_fitness[best_index])
    return ApsoResult(personal_best, personal_fitness, np.array(history), inertia)


class ApsoRefiner:
    """Engine refine hook: :func:`apso_refine` of the poses against each particle's own map.

    ``gains`` collects the rise of the best fitness of every run.
    """

    def __init__(self, settings: ApsoOptions) -> None:
        self.settings = settings
        self.gains: list[float] = []

    def __call__(self, modes: np.ndarray, fitness, rng: np.random.Generator) -> np.ndarray:
        result = apso_refine(modes, fitness, rng, self.settings)
        self.gains.append(float(result.best_history[-1] - result.best_history[0]))
        return result.poses
