"""Degradation detection (MLP on the particle cloud, Hessian geometry) and compensation.

The engine imports this package; nothing here imports the engine.
"""

from slamcore.degradation.compensation import corrected_scores, faithful_scores, phi
from slamcore.degradation.hessian import (
    HessianDetector,
    hessian_confidence,
    hessian_degradation,
    hessian_degrees,
)
from slamcore.degradation.mlp import DegradationMLP, load_mlp, normalize_cloud, subsample_cloud
from slamcore.degradation.monitor import DegradationMonitor, make_monitor

__all__ = [
    "DegradationMLP",
    "DegradationMonitor",
    "HessianDetector",
    "corrected_scores",
    "faithful_scores",
    "hessian_confidence",
    "hessian_degradation",
    "hessian_degrees",
    "load_mlp",
    "make_monitor",
    "normalize_cloud",
    "phi",
    "subsample_cloud",
]
