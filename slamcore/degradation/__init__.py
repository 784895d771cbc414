"""Degradation detection (MLP on the particle cloud, Hessian geometry) and compensation."""

from slamcore.degradation.compensation import corrected_scores, faithful_scores, phi
from slamcore.degradation.geometric import HessianDetector, hessian_degradation
from slamcore.degradation.mlp import DegradationMLP, normalize_cloud, subsample_cloud

__all__ = [
    "DegradationMLP",
    "HessianDetector",
    "corrected_scores",
    "faithful_scores",
    "hessian_degradation",
    "normalize_cloud",
    "phi",
    "subsample_cloud",
]
