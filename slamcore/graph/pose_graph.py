"""A sparse SE(2) pose graph and its Levenberg-Marquardt solver with robust loop edges.

Nodes are poses ``(x, y, theta)`` in the world frame (m, rad). An edge ``(i, j, z, Omega)``
says that node j was seen at ``z`` in node i's frame, with information ``Omega`` (3x3). The
solver linearizes every edge with analytic Jacobians (:func:`edge_normal_blocks`), assembles the
normal equations as a ``scipy.sparse`` matrix (COO -> CSC) and solves them with a sparse LU
(``scipy.sparse.linalg.splu``); the gauge is fixed by holding some nodes (default: the first).

Loop edges can be robust: iteratively reweighted least squares with the Huber kernel or with
Dynamic Covariance Scaling (Agarwal et al. 2013, "Robust map optimization using dynamic
covariance scaling", eq. 11), which scales a loop edge's information by ``s^2``,
``s = min(1, 2 Phi / (Phi + chi2))``. Odometry edges are never down-weighted.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from slamcore.graph._kernels import edge_normal_blocks

__all__ = ["PoseGraph", "OptimizationResult", "robust_weights", "robust_cost", "ROBUST_KERNELS"]

ROBUST_KERNELS = ("huber", "dcs")
_LAMBDA_INITIAL = 1e-5  # Marquardt damping, relative to the Hessian's diagonal
_LAMBDA_MAX = 1e8
_DIAGONAL_FLOOR = 1e-9  # keeps the damped system regular where a node is barely constrained
_ANNEALING_FACTOR = 8.0  # graduated non-convexity: kernel width shrinks by this per iteration
_GNC_START_MEDIAN_FACTOR = 2.0  # ... from this multiple of the median loop-edge chi2


@dataclass(frozen=True, slots=True)
class OptimizationResult:
    """What one optimization produced (arrays are fresh copies the caller may keep).

    ``poses`` (n, 3) are the optimized node poses (m, rad). ``edge_weights`` (e,) are the robust
    scales applied to each edge's information at the solution (1 for odometry edges and for
    inliers; a down-weighted closure has a small weight). ``edge_chi2`` (e,) are the unweighted
    squared Mahalanobis errors at the solution. ``initial_cost``/``final_cost`` are the robust
    costs, ``initial_chi2``/``final_chi2`` the plain sums of chi2.
    """

    poses: np.ndarray
    iterations: int
    initial_chi2: float
    final_chi2: float
    initial_cost: float
    final_cost: float
    edge_weights: np.ndarray
    edge_chi2: np.ndarray
    converged: bool
    elapsed_s: float


def robust_weights(chi2: np.ndarray, kernel: str | None, parameter: float) -> np.ndarray:
    """IRLS weight of each edge for its chi2 (the factor on its information).

    Huber with threshold ``parameter`` on ``sqrt(chi2)``: ``w = min(1, k / sqrt(chi2))``.
    DCS with ``Phi = parameter``: ``w = s^2``, ``s = min(1, 2 Phi / (Phi + chi2))``
    (Agarwal et al. 2013, eq. 11).
    """
    chi2 = np.asarray(chi2, dtype=np.float64)
    if kernel is None:
        return np.ones_like(chi2)
    if kernel == "huber":
        norm = np.sqrt(np.maximum(chi2, 0.0))
        return np.where(norm <= parameter, 1.0, parameter / np.maximum(norm, 1e-300))
    if kernel == "dcs":
        scale = np.minimum(1.0, 2.0 * parameter / (parameter + chi2))
        return scale * scale
    raise ValueError(f"unknown robust kernel {kernel!r}: choose one of {ROBUST_KERNELS} or None")


def robust_cost(chi2: np.ndarray, kernel: str | None, parameter: float) -> np.ndarray:
    """Robust cost ``rho(chi2)`` of each edge, whose IRLS weights :func:`robust_weights` gives.

    Huber: ``chi2`` inside, ``2 k sqrt(chi2) - k^2`` outside. DCS: ``s^2 chi2 + Phi (1 - s)^2``,
    the switchable-constraint cost at its optimal switch (Agarwal et al. 2013, eqs. 5 and 11).
    """
    chi2 = np.asarray(chi2, dtype=np.float64)
    if kernel is None:
        return chi2.copy()
    if kernel == "huber":
        norm = np.sqrt(np.maximum(chi2, 0.0))
        return np.where(norm <= parameter, chi2, 2.0 * parameter * norm - parameter**2)
    if kernel == "dcs":
        scale = np.minimum(1.0, 2.0 * parameter / (parameter + chi2))
        return scale * scale * chi2 + parameter * (1.0 - scale) ** 2
    raise ValueError(f"unknown robust kernel {kernel!r}: choose one of {ROBUST_KERNELS} or None")


class PoseGraph:
    """SE(2) nodes and relative-pose edges; :meth:`optimize` solves for the node poses.

    Nodes and edges are appended; arrays grow by doubling so that adding is O(1) amortized.
    ``robust_edge`` marks the edges a robust kernel may down-weight (loop closures).
    """

    def __init__(self) -> None:
        self._poses = np.zeros((16, 3))
        self._n_nodes = 0
        self._edge_from = np.zeros(16, dtype=np.int64)
        self._edge_to = np.zeros(16, dtype=np.int64)
        self._measurements = np.zeros((16, 3))
        self._information = np.zeros((16, 3, 3))
        self._robust = np.zeros(16, dtype=bool)
        self._n_edges = 0

    # -- building -------------------------------------------------------------------------------

    @property
    def n_nodes(self) -> int:
        return self._n_nodes

    @property
    def n_edges(self) -> int:
        return self._n_edges

    def add_node(self, pose: np.ndarray) -> int:
        """Append a node at ``pose`` (3,) (m, rad, world frame); return its index."""
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be 3 finite numbers, got {pose!r}")
        if self._n_nodes == self._poses.shape[0]:
            self._poses = np.concatenate((self._poses, np.zeros_like(self._poses)))
        self._poses[self._n_nodes] = pose
        self._n_nodes += 1
        return self._n_nodes - 1

    def add_edge(
        self,
        i: int,
        j: int,
        measurement: np.ndarray,
        information: np.ndarray,
        robust: bool = False,
    ) -> int:
        """Append the edge ``z_ij`` (pose of j in i's frame, (3,)) with information (3, 3).

        ``robust`` marks a loop closure that the robust kernel may down-weight. Returns the
        edge's index.
        """
        measurement = np.asarray(measurement, dtype=np.float64)
        information = np.asarray(information, dtype=np.float64)
        if not (0 <= i < self._n_nodes and 0 <= j < self._n_nodes) or i == j:
            raise ValueError(f"edge ({i}, {j}) needs two distinct existing nodes")
        if measurement.shape != (3,) or not np.all(np.isfinite(measurement)):
            raise ValueError(f"measurement must be 3 finite numbers, got {measurement!r}")
        if information.shape != (3, 3) or not np.all(np.isfinite(information)):
            raise ValueError("information must be a finite 3x3 matrix")
        if not np.allclose(information, information.T, atol=1e-9 * np.abs(information).max()):
            raise ValueError("information must be symmetric")
        if self._n_edges == self._edge_from.shape[0]:
            self._grow_edges()
        k = self._n_edges
        self._edge_from[k] = i
        self._edge_to[k] = j
        self._measurements[k] = measurement
        self._information[k] = information
        self._robust[k] = robust
        self._n_edges += 1
        return k

    def _grow_edges(self) -> None:
        self._edge_from = np.concatenate((self._edge_from, np.zeros_like(self._edge_from)))
        self._edge_to = np.concatenate((self._edge_to, np.zeros_like(self._edge_to)))
        self._measurements = np.concatenate((self._measurements, np.zeros_like(self._measurements)))
        self._information = np.concatenate((self._information, np.zeros_like(self._information)))
        self._robust = np.concatenate((self._robust, np.zeros_like(self._robust)))

    def pose(self, node: int) -> np.ndarray:
        """Pose (3,) of one node, a copy."""
        if not 0 <= node < self._n_nodes:
            raise IndexError(f"node {node} is not in the graph ({self._n_nodes} nodes)")
        return self._poses[node].copy()

    def set_poses(self, poses: np.ndarray) -> None:
        """Replace the first ``len(poses)`` node poses (e.g. with an optimization's result)."""
        poses = np.asarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3 or poses.shape[0] > self._n_nodes:
            raise ValueError(f"poses must be (m <= {self._n_nodes}, 3), got {poses.shape}")
        self._poses[: poses.shape[0]] = poses

    # -- views (copies: safe to hand to another thread) -----------------------------------------

    def poses(self) -> np.ndarray:
        """Node poses, a copy (n, 3)."""
        return self._poses[: self._n_nodes].copy()

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Copies of ``(edge_from, edge_to, measurements, information, robust)``."""
        e = self._n_edges
        return (
            self._edge_from[:e].copy(),
            self._edge_to[:e].copy(),
            self._measurements[:e].copy(),
            self._information[:e].copy(),
            self._robust[:e].copy(),
        )

    def copy(self) -> PoseGraph:
        """An independent copy (a snapshot for optimizing in another thread)."""
        other = PoseGraph()
        other._poses = self._poses[: max(self._n_nodes, 1)].copy()
        other._n_nodes = self._n_nodes
        e = max(self._n_edges, 1)
        other._edge_from = self._edge_from[:e].copy()
        other._edge_to = self._edge_to[:e].copy()
        other._measurements = self._measurements[:e].copy()
        other._information = self._information[:e].copy()
        other._robust = self._robust[:e].copy()
        other._n_edges = self._n_edges
        return other

    def memory_bytes(self) -> int:
        """Bytes held by the node and edge arrays."""
        arrays = (self._poses, self._edge_from, self._edge_to, self._measurements)
        return int(sum(a.nbytes for a in arrays) + self._information.nbytes + self._robust.nbytes)

    # -- solving --------------------------------------------------------------------------------

    def optimize(
        self,
        max_iterations: int = 30,
        robust: str | None = "dcs",
        robust_parameter: float = 1.0,
        fixed: np.ndarray | list[int] | None = None,
        tolerance: float = 1e-8,
    ) -> OptimizationResult:
        """Levenberg-Marquardt on the whole graph; returns the result, changes nothing here.

        Parameters
        ----------
        max_iterations : most linear solves.
        robust : ``"huber"``, ``"dcs"`` or ``None``: the kernel applied to robust (loop) edges.
        robust_parameter : Huber's threshold on ``sqrt(chi2)`` or DCS's ``Phi`` (chi2 units).
        fixed : node indices held at their poses (default: node 0).
        tolerance : stop when the relative decrease of the robust cost is below this.

        Notes
        -----
        Each iteration recomputes the IRLS weights from the current errors, solves
        ``(H + lambda diag(H)) dx = -b`` with a sparse LU, and accepts the step only if the
        robust cost decreases (Marquardt's damping schedule, x10 / x0.1). The robust kernel is
        graduated (Yang et al. 2020, "Graduated non-convexity for robust spatial perception"):
        its parameter starts at twice the median loop-edge chi2 and shrinks by 8x per
        iteration to ``robust_parameter``; only then may the solver stop.
        """
        if robust is not None and robust not in ROBUST_KERNELS:
            raise ValueError(f"unknown robust kernel {robust!r}: choose {ROBUST_KERNELS} or None")
        start = time.perf_counter()
        n = self._n_nodes
        edge_from, edge_to, measurements, information, robust_edge = self.edges()
        poses = self.poses()
        fixed_nodes = np.array([0] if fixed is None else list(fixed), dtype=np.int64)
        if n == 0:
            raise ValueError("the graph has no nodes")
        free = np.ones(n, dtype=bool)
        free[fixed_nodes[(fixed_nodes >= 0) & (fixed_nodes < n)]] = False
        variable = np.full(n, -1, dtype=np.int64)
        variable[free] = np.arange(int(free.sum()))
        n_variables = 3 * int(free.sum())

        def evaluate(p: np.ndarray, parameter: float):
            ones = np.ones(edge_from.shape[0])
            _, chi2, _, _ = edge_normal_blocks(
                p, edge_from, edge_to, measurements, information, ones
            )
            weights = np.where(robust_edge, robust_weights(chi2, robust, parameter), 1.0)
            cost = np.where(robust_edge, robust_cost(chi2, robust, parameter), chi2)
            return chi2, weights, float(cost.sum())

        chi2, weights, initial_cost = evaluate(poses, robust_parameter)
        initial_chi2 = float(chi2.sum())
        # Graduated non-convexity: start the kernel wide enough to hold the typical closure
        # (twice the median chi2: a minority of outliers stays outside) and shrink it to
        # robust_parameter, so that right closures far from a drifted initial guess still pull.
        parameter = robust_parameter
        if robust is not None and robust_edge.any():
            typical = _GNC_START_MEDIAN_FACTOR * float(np.median(chi2[robust_edge]))
            parameter = max(robust_parameter, np.sqrt(typical) if robust == "huber" else typical)
        chi2, weights, cost = evaluate(poses, parameter)
        damping = _LAMBDA_INITIAL
        iterations = 0
        converged = n_variables == 0 or edge_from.shape[0] == 0
        while not converged and iterations < max_iterations:
            iterations += 1
            if parameter > robust_parameter:
                parameter = max(robust_parameter, parameter / _ANNEALING_FACTOR)
                chi2, weights, cost = evaluate(poses, parameter)
            _, _, hessian_blocks, gradient_blocks = edge_normal_blocks(
                poses, edge_from, edge_to, measurements, information, weights
            )
            hessian, gradient = _assemble(
                hessian_blocks, gradient_blocks, edge_from, edge_to, variable, n_variables
            )
            diagonal = hessian.diagonal()
            while True:
                damped = hessian + sp.diags(damping * diagonal + _DIAGONAL_FLOOR, format="csc")
                step = spla.splu(damped.tocsc()).solve(-gradient)
                candidate = poses.copy()
                candidate[free] += step.reshape(-1, 3)
                candidate[:, 2] = (candidate[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
                new_chi2, new_weights, new_cost = evaluate(candidate, parameter)
                if new_cost <= cost:
                    break
                damping *= 10.0
                if damping > _LAMBDA_MAX:
                    break
            if damping > _LAMBDA_MAX:
                # no descent left at this kernel width: a minimum, unless the kernel still shrinks
                damping = _LAMBDA_INITIAL
                converged = parameter <= robust_parameter
                continue
            decrease = (cost - new_cost) / max(cost, 1e-300)
            poses, chi2, weights, cost = candidate, new_chi2, new_weights, new_cost
            damping = max(damping * 0.1, 1e-12)
            small = decrease < tolerance or np.abs(step).max() < 1e-10
            converged = small and parameter <= robust_parameter
        return OptimizationResult(
            poses=poses,
            iterations=iterations,
            initial_chi2=initial_chi2,
            final_chi2=float(chi2.sum()),
            initial_cost=initial_cost,
            final_cost=cost,
            edge_weights=weights,
            edge_chi2=chi2,
            converged=converged,
            elapsed_s=time.perf_counter() - start,
        )


def _assemble(
    hessian_blocks: np.ndarray,
    gradient_blocks: np.ndarray,
    edge_from: np.ndarray,
    edge_to: np.ndarray,
    variable: np.ndarray,
    n_variables: int,
) -> tuple[sp.csc_matrix, np.ndarray]:
    """Sum the per-edge blocks into the sparse normal equations over the free variables.

    ``variable[node]`` is the node's block index among the free nodes, -1 for a fixed node.
    Duplicate COO entries add up when converted to CSC.
    """
    block_row = np.stack((edge_from, edge_from, edge_to, edge_to), axis=1)  # (e, 4)
    block_col = np.stack((edge_from, edge_to, edge_from, edge_to), axis=1)
    var_row = variable[block_row]
    var_col = variable[block_col]
    offsets = np.arange(3)
    rows = 3 * var_row[:, :, None, None] + offsets[None, None, :, None]
    cols = 3 * var_col[:, :, None, None] + offsets[None, None, None, :]
    keep = (var_row >= 0) & (var_col >= 0)
    mask = np.broadcast_to(keep[:, :, None, None], hessian_blocks.shape)
    hessian = sp.coo_matrix(
        (
            hessian_blocks[mask],
            (np.broadcast_to(rows, mask.shape)[mask], np.broadcast_to(cols, mask.shape)[mask]),
        ),
        shape=(n_variables, n_variables),
    ).tocsc()
    gradient = np.zeros(n_variables)
    node_of_block = np.stack((edge_from, edge_to), axis=1)  # (e, 2)
    var_of_block = variable[node_of_block]
    free_block = var_of_block >= 0
    index = 3 * var_of_block[free_block][:, None] + offsets[None, :]
    np.add.at(gradient, index.ravel(), gradient_blocks[free_block].ravel())
    return hessian, gradient
