"""Optimizing a snapshot of the loop closer's graph, and the correction that comes out of it.

The split lets the engine optimize in a background thread: :class:`GraphSnapshot` holds copies
of everything the solver reads, :func:`optimize_snapshot` is a pure function of it (its numba
kernels release the GIL), and the :class:`Correction` it returns is applied later, in the
engine's own thread, by :meth:`slamcore.graph.loop_closure.LoopCloser.apply`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.geometry import compose, inverse
from slamcore.graph.pose_graph import OptimizationResult, PoseGraph

__all__ = ["GraphSnapshot", "Correction", "optimize_snapshot"]


@dataclass(frozen=True, slots=True, eq=False)
class GraphSnapshot:
    """An independent copy of the graph and solver settings at one moment.

    ``loop_edges`` (k,) are the graph's edge indices of accepted closures; ``generation`` is
    the loop closer's correction count when the snapshot was taken (a correction made from an
    older generation is refused).
    """

    graph: PoseGraph
    loop_edges: np.ndarray
    robust: str | None
    robust_parameter: float
    max_iterations: int
    generation: int


@dataclass(frozen=True, slots=True, eq=False)
class Correction:
    """An optimization's outcome, ready for the engine to apply.

    Attributes
    ----------
    poses : float64 (n, 3), optimized poses of the snapshot's nodes 0..n-1 (world frame).
    previous_poses : float64 (n, 3), the same nodes' poses before the optimization.
    transform : float64 (3,), the rigid correction of the latest snapshot node,
        ``T = new_latest (+) old_latest^-1``: ``compose(T, p)`` moves any world pose ``p`` of
        the old estimate near the trajectory's end into the corrected frame.
    loop_segments : float64 (k, 2, 2), optimized ``(anchor xy, node xy)`` of each accepted
        closure, for drawing.
    loop_weights : float64 (k,), each closure's robust weight (small = rejected by the kernel).
    result : the solver's statistics.
    generation : the snapshot's generation.
    """

    poses: np.ndarray
    previous_poses: np.ndarray
    transform: np.ndarray
    loop_segments: np.ndarray
    loop_weights: np.ndarray
    result: OptimizationResult
    generation: int

    @property
    def latest_node(self) -> int:
        return self.poses.shape[0] - 1

    @property
    def old_latest_pose(self) -> np.ndarray:
        return self.previous_poses[-1].copy()

    @property
    def new_latest_pose(self) -> np.ndarray:
        return self.poses[-1].copy()

    def correct(self, poses: np.ndarray) -> np.ndarray:
        """Move world poses (..., 3) of the old estimate by :attr:`transform`."""
        return compose(self.transform, np.asarray(poses, dtype=np.float64))


def optimize_snapshot(snapshot: GraphSnapshot) -> Correction:
    """Optimize a snapshot (safe in any thread: it reads only the snapshot's own copies)."""
    graph = snapshot.graph
    previous = graph.poses()
    result = graph.optimize(
        max_iterations=snapshot.max_iterations,
        robust=snapshot.robust,
        robust_parameter=snapshot.robust_parameter,
    )
    edge_from, edge_to, _, _, _ = graph.edges()
    loops = snapshot.loop_edges
    segments = np.stack(
        (result.poses[edge_from[loops], :2], result.poses[edge_to[loops], :2]), axis=1
    ).reshape(-1, 2, 2)
    transform = compose(result.poses[-1], inverse(previous[-1]))
    return Correction(
        poses=result.poses,
        previous_poses=previous,
        transform=transform,
        loop_segments=segments,
        loop_weights=result.edge_weights[loops].copy(),
        result=result,
        generation=snapshot.generation,
    )
