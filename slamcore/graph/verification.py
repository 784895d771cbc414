"""Checks that keep a loop closure from being wrong: drift model, Mahalanobis and pairwise gates.

A match that scores well can still be wrong where the world repeats itself (a corridor with a
door every 7 m). Three checks, each cheap:

1. ambiguity: the best *distinct* second peak of the search must score clearly lower
   (done by :class:`~slamcore.graph.correlative.CorrelativeMatcher`, judged by the caller);
2. consistency with the graph: the correction the closure asks for, ``between(graph estimate,
   match)``, must lie inside the drift accumulated since the last closure (a chi2 gate with the
   drift covariance of :func:`drift_covariance`; Neira and Tardos 2001 call it individual
   compatibility);
3. pairwise consistency: two closures found close together in time must agree on the loop they
   imply (Olson 2009, "Recognizing places using spectrally clustered local matches", uses the
   same pairwise loop test; here it is the simplest form, a chi2 gate on two closures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.geometry import between, compose

__all__ = [
    "Closure",
    "drift_covariance",
    "mahalanobis2",
    "pairwise_loop_error",
    "without_axis",
]

_DRIFT_FLOOR_XY = 0.1  # m: even right after a closure the estimate is not exact
_DRIFT_FLOOR_THETA = 0.02  # rad


@dataclass(frozen=True, slots=True, eq=False)
class Closure:
    """A verified match of node ``node`` in submap anchored at node ``anchor``.

    ``measurement`` (3,) is the node's pose in the anchor frame; ``information`` (3, 3) is in
    the graph's edge-error coordinates (translation in the node's frame). ``weak_axis`` (2,),
    a unit vector in the anchor frame, is set for a closure along a corridor: the scan fits
    as well slid along it, so the closure has no information along it (None: fixes all three).
    """

    anchor: int
    node: int
    submap: int
    measurement: np.ndarray
    information: np.ndarray
    score: float
    ambiguity: float
    mahalanobis2: float
    weak_axis: np.ndarray | None = None


def drift_covariance(travel: float, drift_per_metre: float, heading_per_metre: float) -> np.ndarray:
    """Covariance (3, 3) of a relative pose after ``travel`` metres of dead reckoning.

    A diagonal model: std ``drift_per_metre * travel`` (m) in x and y and
    ``heading_per_metre * travel`` (rad) in heading, each with a small floor.
    """
    sigma_xy = np.hypot(_DRIFT_FLOOR_XY, drift_per_metre * travel)
    sigma_theta = np.hypot(_DRIFT_FLOOR_THETA, heading_per_metre * travel)
    return np.diag([sigma_xy**2, sigma_xy**2, sigma_theta**2])


def mahalanobis2(error: np.ndarray, covariance: np.ndarray) -> float:
    """Squared Mahalanobis norm ``e^T C^-1 e`` of ``error`` (3,) under ``covariance`` (3, 3)."""
    error = np.asarray(error, dtype=np.float64)
    return float(error @ np.linalg.solve(covariance, error))


def without_axis(error: np.ndarray, axis: np.ndarray | None, heading: float = 0.0) -> np.ndarray:
    """``error`` (3,) with its translation along ``axis`` removed (axis (2,) given in a frame
    turned by ``heading`` from the error's frame; None leaves the error as it is)."""
    error = np.array(error, dtype=np.float64)
    if axis is None:
        return error
    c, s = np.cos(heading), np.sin(heading)
    u = np.array([c * axis[0] - s * axis[1], s * axis[0] + c * axis[1]])
    error[:2] -= u * float(u @ error[:2])
    return error


def pairwise_loop_error(first: Closure, second: Closure, poses: np.ndarray) -> np.ndarray:
    """Error (3,) of the loop that two closures close through the graph's estimates.

    In the first anchor's frame, the second node is predicted twice: through the first closure
    and the odometry from the first node to the second (``z1 (+) x_j1^-1 x_j2``), and through
    the graph from the first anchor to the second plus the second closure
    (``x_a1^-1 x_a2 (+) z2``). Two correct closures agree up to the drift of those two short
    graph paths.
    """
    through_first = compose(first.measurement, between(poses[first.node], poses[second.node]))
    through_second = compose(between(poses[first.anchor], poses[second.anchor]), second.measurement)
    return between(through_first, through_second)
