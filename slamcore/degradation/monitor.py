"""The degradation degree of the current filter update, from its scan matches.

The improved proposal reports every ``match_all`` (start poses and the :class:`MatchBatch`) to
a :class:`DegradationMonitor`; the compensation hooks of :mod:`slamcore.engine.variants` read
the degrees and weak axes it keeps. With the detector ``"off"`` it only records the matches
(benchmarks look at them).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from slamcore.degradation import _kernels as kernels
from slamcore.degradation.hessian import HESSIAN_THRESHOLD, HessianDetector, calibrated_threshold
from slamcore.degradation.mlp import DegradationMLP, load_mlp

__all__ = ["DETECTORS", "DegradationMonitor", "make_monitor"]

DETECTORS = ("off", "mlp", "mlp_faithful", "hessian")


class DegradationMonitor:
    """Degradation degree of the current filter update, from the last scan match.

    ``degrees`` (N,) in [0, 1] per particle (the MLP gives one value for the cloud); ``axes``
    (N, 2) unit vectors of the weakly constrained direction in the world frame. ``latencies``
    collects the detector's inference times (s), ``history`` the cloud's mean degree of every
    update.

    Parameters
    ----------
    detector : ``"off"``, ``"mlp"``, ``"mlp_faithful"`` or ``"hessian"``.
    mlp : the network of the MLP detectors.
    hessian_threshold : raw Hessian degree at which the confidence is 0.5.
    """

    def __init__(
        self,
        detector: str,
        mlp: DegradationMLP | None = None,
        hessian_threshold: float = HESSIAN_THRESHOLD,
    ) -> None:
        if detector not in DETECTORS:
            raise ValueError(f"detector: one of {DETECTORS} (got {detector!r})")
        self.detector = detector
        self.mlp = mlp
        self.hessian = HessianDetector(hessian_threshold)
        self.starts: np.ndarray | None = None
        self.batch = None
        self.n_score_points = 0
        self.degrees = np.zeros(0)
        self.axes = np.zeros((0, 2))
        self.latencies: list[float] = []
        self.history: list[float] = []

    @property
    def hessian_threshold(self) -> float:
        return self.hessian.threshold

    def observe(self, starts: np.ndarray, batch, n_score_points: int = 0) -> None:
        """Take one ``match_all``: start poses (N, 3), its batch, the end points it scored."""
        self.starts = np.array(starts, dtype=np.float64)
        self.batch = batch
        self.n_score_points = n_score_points
        if self.detector == "off":
            return
        started = time.perf_counter()
        modes = np.asarray(batch.poses, dtype=np.float64)
        n = modes.shape[0]
        if self.detector in ("mlp", "mlp_faithful"):
            self.degrees = np.full(n, self.mlp.degree(modes))
            self.axes = np.empty((n, 2))
            self.axes[:] = _cloud_major_axis(modes[:, :2])
        else:
            self.degrees, self.axes = self.hessian(np.asarray(batch.hessians))
        self.latencies.append(time.perf_counter() - started)
        self.history.append(float(self.degrees.sum()) / max(n, 1))


def make_monitor(detector: str, weights_path: str | Path | None = None) -> DegradationMonitor:
    """The monitor of ``detector``: the MLP loaded once, or the Hessian detector with the
    weights file's calibrated threshold (default file: the shipped ``mlp_weights.npz``)."""
    if detector in ("mlp", "mlp_faithful"):
        return DegradationMonitor(detector, load_mlp(detector, weights_path))
    if detector == "hessian":
        return DegradationMonitor(detector, hessian_threshold=calibrated_threshold(weights_path))
    return DegradationMonitor(detector)


def _cloud_major_axis(xy: np.ndarray) -> np.ndarray:
    axis = np.empty(2)
    kernels.cloud_major_axis(np.ascontiguousarray(xy, dtype=np.float64), axis)
    return axis
