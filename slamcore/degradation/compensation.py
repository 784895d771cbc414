"""Degradation-aware score weighting (adaptive compensation paper, Algorithm 2).

Notes
-----
"An adaptive compensation strategy for sensors based on the degree of degradation",
Algorithm 2, line 10: ``phi = -exp(0.7 c) + exp(0.35) + 1`` scales each candidate pose's scan
match score, where ``c`` in [0, 1] is the degradation degree. ``phi(0.5) = 1``; it falls as
``c`` rises (``phi(1) ~ 0.405``) and exceeds 1 below ``c = 0.5`` (``phi(0) ~ 1.419``).

Line 4 of Algorithm 2 computes the initial (odometry) pose's score ``s_i`` without ``phi``;
line 10 multiplies the score of every pose the scan matcher moves to by ``phi``. So:

- among the matcher's candidates, the common factor ``phi`` cannot change the arg-max
  (:func:`faithful_scores`);
- against the unscaled initial pose it does: a match is kept only when
  ``phi * s_match > s_initial``, an all-or-nothing switch to the odometry pose when ``phi < 1``
  (``slamcore.engine.variants.OdometryAcceptance`` implements exactly that in the engine).

:func:`corrected_scores` shrinks each candidate's gain over the odometry pose by
``min(phi, 1)``; it is an affine map of the scores with a positive slope, so it narrows the
margins but never changes which pose wins. The engine's corrected compensation therefore acts
on the pose, not on the score (``slamcore.engine.variants.OdometryPreference``): it shrinks the
correction along the degenerate axis only.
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
