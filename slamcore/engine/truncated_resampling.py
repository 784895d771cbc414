"""Truncated resampling by the cumulative weight share H (multi-sensor fusion RBPF paper, 3.2).

Notes
-----
"Robot SLAM Method Based on Multi-Sensor Fusion", section 3.2, eq. (9): sort the weights in
descending order and build ``H(w_k) = sum_{i<=k} w_i / sum_i w_i``. Particles with ``H < 1/2``
are kept, with special emphasis on the three heaviest; ``A`` is the position of a randomly
chosen particle, ``B`` the position where ``H`` reaches 1/2, and resampling is done within
``[A, B]``.

Two variants are offered:

- ``faithful``: exactly the steps above. The three heaviest particles are copied once each,
  then the remaining slots are drawn by systematic resampling from sorted positions ``[A, B]``
  with ``A`` drawn uniformly from ``[0, B]``. When ``A > 2`` every particle between the top
  three and ``A`` is lost, so diversity collapses quickly when few particles carry the mass.
- ``corrected``: ``A`` is fixed at 0, i.e. the whole head ``[0, B]`` of the sorted set
  survives (the three heaviest always included), and slots are drawn by systematic resampling
  over it. This keeps the paper's intent (drop the light tail that holds less than half of
  the mass) without the random loss of good particles.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from slamcore.engine.resampling import systematic_resample

__all__ = ["cumulative_share", "truncation_head", "TruncatedResampler"]

TOP_KEPT = 3  # the paper keeps the three heaviest particles in any case


def cumulative_share(weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(order, H)``: indices sorting ``weights`` descending, and eq. (9)'s H per rank."""
    weights = np.asarray(weights, dtype=np.float64)
    order = np.argsort(-weights, kind="stable")
    sorted_weights = weights[order]
    total = sorted_weights.sum()
    if not np.isfinite(total) or total <= 0.0:
        share = np.arange(1, weights.size + 1, dtype=np.float64) / max(weights.size, 1)
    else:
        share = np.cumsum(sorted_weights) / total
    return order, share


def truncation_head(weights: np.ndarray) -> tuple[np.ndarray, int]:
    """Return ``(order, B)``: sorted order and the rank ``B`` where H first reaches 1/2.

    Ranks ``0..B`` are the particles the method keeps: all those with ``H < 1/2`` plus the one
    at which H reaches 1/2; ``B`` is at least ``min(2, N - 1)`` so the three heaviest survive.
    """
    order, share = cumulative_share(weights)
    reach = int(np.searchsorted(share, 0.5 - 1e-12, side="left"))
    head_end = max(reach, min(TOP_KEPT - 1, len(order) - 1))
    return order, min(head_end, len(order) - 1)


class TruncatedResampler:
    """Resampling strategy: H-truncated head, three heaviest kept, systematic draw in [A, B].

    Parameters
    ----------
    variant : "faithful" or "corrected" (see module notes).
    """

    def __init__(self, variant: Literal["faithful", "corrected"] = "corrected") -> None:
        if variant not in ("faithful", "corrected"):
            raise ValueError(f"variant: must be 'faithful' or 'corrected' (got {variant!r})")
        self.variant = variant

    def __call__(self, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Return parent indices, shape (N,), for normalized or unnormalized ``weights``."""
        weights = np.asarray(weights, dtype=np.float64)
        n = weights.size
        order, head_end = truncation_head(weights)
        top = order[: min(TOP_KEPT, n)]
        start = int(rng.integers(0, head_end + 1)) if self.variant == "faithful" else 0
        window = order[start : head_end + 1]
        remaining = n - top.size
        if remaining <= 0:
            return top[:n].copy()
        window_weights = weights[window]
        if window_weights.sum() <= 0.0:
            window_weights = np.ones_like(window_weights)
        drawn = window[systematic_resample(window_weights, rng, remaining)]
        return np.concatenate([top, drawn]).astype(np.int64)
