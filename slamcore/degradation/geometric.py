"""Geometric degradation detector from the scan matcher's Hessian.

The Gauss-Newton Hessian ``H = J^T J`` of a scan match (over x, y, theta) measures how well
the scan constrains each direction. In a long smooth corridor the translational block has one
tiny eigenvalue (along the corridor). The degree is ``1 - sqrt(lambda_min / lambda_max)`` of
the 2x2 translational block, so 0 means isotropic constraints and 1 a fully degenerate one.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hessian_degradation", "HessianDetector"]


def hessian_degradation(hessian: np.ndarray) -> float:
    """Degradation degree in [0, 1] from a 3x3 (or 2x2) scan-match Hessian."""
    block = np.asarray(hessian, dtype=np.float64)[:2, :2]
    if not np.all(np.isfinite(block)):
        return 1.0
    eigenvalues = np.linalg.eigvalsh(0.5 * (block + block.T))
    largest = eigenvalues[-1]
    if largest <= 0.0:
        return 1.0
    ratio = max(eigenvalues[0], 0.0) / largest
    return float(1.0 - np.sqrt(ratio))


class HessianDetector:
    """Classifies a scan match as degraded when its degree exceeds ``threshold``."""

    def __init__(self, threshold: float = 0.8) -> None:
        self.threshold = threshold

    def degree(self, hessian: np.ndarray) -> float:
        return hessian_degradation(hessian)

    def is_degraded(self, hessian: np.ndarray) -> bool:
        return self.degree(hessian) > self.threshold
