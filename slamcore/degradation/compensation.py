"""Degradation-aware score weighting (adaptive compensation paper, Algorithm 2).

Notes
-----
"An adaptive compensation strategy for sensors based on the degree of degradation",
Algorithm 2, line 10: ``phi = -exp(0.7 c) + exp(0.35) + 1`` scales each candidate pose's scan
match score, where ``c`` in [0, 1] is the degradation degree. ``phi(0.5) = 1``; it falls as
``c`` rises (``phi(1) ~ 0.405``) and exceeds 1 below ``c = 0.5`` (``phi(0) ~ 1.419``).

As published, every candidate of one scan match is multiplied by the same ``phi``, so the
arg-max (the chosen pose) cannot change: the factor only rescales the particle's score. The
``corrected`` variant applies ``phi`` to the *gain* of the match over the odometry pose:
``score_initial + phi * (score_candidate - score_initial)`` clipped to ``phi <= 1``, so a
degraded match must beat the odometry pose by a larger margin before it moves the particle,
which is what the paper says it wants ("the pose given by the odometer is favored").
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["phi", "faithful_scores", "corrected_scores"]


def phi(degree: float | np.ndarray) -> float | np.ndarray:
    """Sensor impact factor ``phi(c) = -e^(0.7 c) + e^0.35 + 1`` (Algorithm 2, line 10)."""
    return -np.exp(0.7 * np.asarray(degree, dtype=np.float64)) + math.exp(0.35) + 1.0


def faithful_scores(scores: np.ndarray, degree: float) -> np.ndarray:
    """Algorithm 2 as published: every candidate score times ``phi(c)``."""
    return np.asarray(scores, dtype=np.float64) * float(phi(degree))


def corrected_scores(scores: np.ndarray, initial_score: float, degree: float) -> np.ndarray:
    """Shrink each candidate's gain over the odometry pose's score by ``min(phi(c), 1)``."""
    factor = min(float(phi(degree)), 1.0)
    scores = np.asarray(scores, dtype=np.float64)
    return initial_score + factor * (scores - initial_score)
