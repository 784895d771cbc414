"""Adaptive resampling: the effective sample size and pluggable resampling strategies.

A strategy is any callable ``(weights (N,) normalized, rng) -> parents (N_new,) int64``; the
engine resamples only when ``N_eff < threshold * N`` (Grisetti et al. 2007, section IV,
eq. 14). :func:`slamcore.engine.build.make_resampler` makes the one that ``filter.resampling``
names (this module's systematic one, or :mod:`slamcore.engine.truncated_resampling`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = [
    "Resampler",
    "normalize_log_weights",
    "n_effective",
    "systematic_resample",
    "SystematicResampler",
]


class Resampler(Protocol):
    """A resampling strategy: indices of the parents of the new particle set."""

    def __call__(self, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


def normalize_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Normalized weights (N,) from log-weights (N,); non-finite log-weights get weight 0.

    When every log-weight is non-finite the weights are uniform.
    """
    log_weights = np.asarray(log_weights, dtype=np.float64)
    finite = np.isfinite(log_weights)
    if not finite.any():
        return np.full(log_weights.shape, 1.0 / max(log_weights.size, 1))
    shifted = np.where(finite, log_weights - log_weights[finite].max(), -np.inf)
    weights = np.exp(shifted)
    return weights / weights.sum()


def n_effective(weights: np.ndarray) -> float:
    """Effective sample size ``1 / sum(w_i^2)`` of normalized weights (Grisetti 2007, eq. 14)."""
    weights = np.asarray(weights, dtype=np.float64)
    total = weights.sum()
    if weights.size == 0 or not np.isfinite(total) or total <= 0.0:
        return 0.0
    weights = weights / total
    return float(1.0 / np.dot(weights, weights))


def systematic_resample(
    weights: np.ndarray, rng: np.random.Generator, count: int | None = None
) -> np.ndarray:
    """Low-variance (systematic) resampling: one uniform offset, ``count`` evenly spaced pointers.

    Each particle ``i`` is copied ``floor(count * w_i)`` or ``ceil(count * w_i)`` times.

    Notes
    -----
    Probabilistic Robotics, Table 4.4 (low_variance_sampler).
    """
    weights = np.asarray(weights, dtype=np.float64)
    count = weights.size if count is None else int(count)
    cumulative = np.cumsum(weights / weights.sum())
    cumulative[-1] = 1.0
    pointers = (rng.random() + np.arange(count, dtype=np.float64)) / count
    parents = np.searchsorted(cumulative, pointers, side="right")
    return np.minimum(parents, weights.size - 1).astype(np.int64)


class SystematicResampler:
    """The default strategy: :func:`systematic_resample` to the same particle count."""

    def __call__(self, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return systematic_resample(weights, rng)
