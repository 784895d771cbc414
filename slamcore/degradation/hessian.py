"""Geometric degradation detector from the scan matcher's Gauss-Newton Hessian.

The Hessian ``H = J^T J`` of a scan match (over x, y, theta) measures how well the scan
constrains each direction. In a long smooth corridor the translational block has one tiny
eigenvalue (along the corridor). The raw degree is ``1 - sqrt(lambda_min / lambda_max)`` of the
2x2 translational block: 0 for isotropic constraints, 1 for a fully degenerate one. A logistic
around a calibrated threshold turns it into a confidence ``c`` in [0, 1], comparable with the
MLP's class probability (adaptive compensation paper, Algorithm 2 takes ``c``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slamcore.degradation import _kernels as kernels
from slamcore.degradation.mlp import default_weights_path

__all__ = [
    "HESSIAN_THRESHOLD",
    "HESSIAN_SOFTNESS",
    "HessianDetector",
    "calibrated_threshold",
    "hessian_confidence",
    "hessian_degradation",
    "hessian_degrees",
]

HESSIAN_THRESHOLD = 0.45
"""Default threshold on ``1 - sqrt(lambda_min / lambda_max)`` (the shipped weights file holds
the one calibrated by ``ops/bench/train_degradation.py``, see :func:`calibrated_threshold`)."""
HESSIAN_SOFTNESS = 0.05
"""Width of the logistic that turns the Hessian degree into a confidence, dimensionless."""


def hessian_degradation(hessian: np.ndarray) -> float:
    """Raw degradation degree in [0, 1] of one 3x3 (or 2x2) scan-match Hessian.

    The slow, obvious reference of :func:`hessian_degrees` (non-finite or non-positive blocks
    give 1).
    """
    block = np.asarray(hessian, dtype=np.float64)[:2, :2]
    if not np.all(np.isfinite(block)):
        return 1.0
    eigenvalues = np.linalg.eigvalsh(0.5 * (block + block.T))
    largest = eigenvalues[-1]
    if largest <= 0.0:
        return 1.0
    ratio = max(eigenvalues[0], 0.0) / largest
    return float(1.0 - np.sqrt(ratio))


def hessian_degrees(hessians: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Raw degree (N,) and weak axis (N, 2) of the translational blocks of Hessians (N, 3, 3).

    :func:`hessian_degradation` for every particle in one numba call; the axis is the unit
    eigenvector of the smallest eigenvalue, in the frame of the Hessian (world).
    """
    hessians = np.ascontiguousarray(hessians, dtype=np.float64).reshape(-1, 3, 3)
    degrees = np.empty(hessians.shape[0])
    axes = np.empty((hessians.shape[0], 2))
    kernels.hessian_degrees(hessians, degrees, axes)
    return degrees, axes


def hessian_confidence(raw: np.ndarray, threshold: float = HESSIAN_THRESHOLD) -> np.ndarray:
    """Degradation confidence ``c`` in [0, 1] from the raw Hessian degree: 0.5 at ``threshold``.

    The raw degree of a corridor is about 0.6 and of a room about 0.25, which ``phi`` would
    barely tell apart (``phi(0.6) = 0.90``); the MLP's ``c`` is a class probability, so the
    Hessian degree is mapped to one by a logistic around the calibrated threshold.
    """
    raw = np.ascontiguousarray(raw, dtype=np.float64).ravel()
    out = np.empty_like(raw)
    kernels.logistic_confidence(raw, threshold, HESSIAN_SOFTNESS, out)
    return out


def calibrated_threshold(weights_path: str | Path | None = None) -> float:
    """The threshold stored as ``hessian_threshold`` in the weights file (default: the shipped
    ``mlp_weights.npz``), else :data:`HESSIAN_THRESHOLD`."""
    path = Path(weights_path or default_weights_path())
    if path.exists():
        with np.load(path) as data:
            if "hessian_threshold" in data:
                return float(data["hessian_threshold"])
    return HESSIAN_THRESHOLD


class HessianDetector:
    """Per-particle degradation confidence and weak axis from the scan matches' Hessians.

    Parameters
    ----------
    threshold : raw degree at which the confidence is 0.5 (dimensionless).
    """

    def __init__(self, threshold: float = HESSIAN_THRESHOLD) -> None:
        self.threshold = float(threshold)

    @classmethod
    def calibrated(cls, weights_path: str | Path | None = None) -> HessianDetector:
        """The detector with the calibrated threshold (:func:`calibrated_threshold`)."""
        return cls(calibrated_threshold(weights_path))

    def __call__(self, hessians: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Confidence (N,) in [0, 1] and weak axis (N, 2) of Hessians (N, 3, 3)."""
        raw, axes = hessian_degrees(hessians)
        return hessian_confidence(raw, self.threshold), axes
