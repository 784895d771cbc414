"""Wide scan-to-submap search: branch-and-bound correlative matching plus a local refinement.

Implements Hess et al. 2016, "Real-time loop closure in 2D LIDAR SLAM", section V: every pose of
a window (linear offsets on the grid's cells, angles at the step of eq. 7) is scored by the mean
likelihood of the scan's points, and branch and bound over a max-precomputation stack finds the
best one exactly while scoring only a tiny fraction of them. A second search that excludes the
best peak's neighbourhood gives the best *distinct* peak, so that callers can reject ambiguous
matches (a corridor, or doors every few metres).

The best pose is then refined by Gauss-Newton on the metric distance field, and the match's
information matrix is ``J^T J / sigma^2`` of the point-to-wall distances at the solution
(scaled to a number of independent points): along a featureless corridor the distances do not
change with the corridor-axis offset, so the information along that axis is near zero.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from slamcore.geometry import transform_points
from slamcore.graph._kernels import branch_and_bound, distance_residuals, see_through
from slamcore.graph.submap import DISTANCE_STEPS_PER_CELL, Submap

__all__ = ["CorrelativeMatcher", "MatchResult", "angular_step"]

_BORDER_SHARE_OF_EXCLUSION = 0.25  # peaks this close to the window's edge (x exclusion) flagged
_SECOND_PEAK_FLOOR = 0.5  # second peaks below this fraction of the best are reported as 0
_WALL_STEPS = DISTANCE_STEPS_PER_CELL // 2  # a cell within half a cell of a hit is wall
_REFINE_MAX_SHIFT_CELLS = 3.0  # a refinement moving farther than this from B&B is dropped
_REFINE_ITERATIONS = 8
_GRADIENT_SMOOTHING_CELLS = 1.0  # std (cells) of the blur of the distance field for refinement
_INFORMATION_FLOOR = 1e-6  # regularizes directions with no information at all


def angular_step(resolution: float, max_range: float) -> float:
    """Angular search step (rad) moving the farthest point by at most one cell (Hess eq. 7)."""
    max_range = max(float(max_range), resolution)
    return math.acos(1.0 - resolution**2 / (2.0 * max_range**2))


@dataclass(frozen=True, slots=True)
class MatchResult:
    """The best pose of a scan in a submap's frame, with its quality.

    ``pose`` (3,) is the scan frame's pose in the submap (anchor) frame (m, rad). ``score`` in
    [0, 1] is the mean likelihood of the points in observed cells at the branch-and-bound
    optimum; ``second_score`` the best score farther than ``exclusion`` from it (0 when below
    half of ``score``), ``second_pose`` that peak's pose (None when there is none).
    ``at_border`` says the peak lies on the window's edge (within a quarter of the exclusion
    radius), where the true optimum may be outside the window. ``information`` (3, 3) is the
    match's information in the coordinates ``(x, y, theta)`` of the submap frame (1/m^2,
    1/rad^2). ``inlier_fraction`` is the share of points within 3 ``likelihood_sigma`` of a
    wall at the final pose; ``see_through_fraction`` the share of beams that cross a submap
    wall more than 3 ``likelihood_sigma`` before their end.
    """

    pose: np.ndarray
    score: float
    second_score: float
    information: np.ndarray
    inlier_fraction: float
    see_through_fraction: float
    at_border: bool
    elapsed_s: float
    second_pose: np.ndarray | None = None

    @property
    def ambiguity(self) -> float:
        """``second_score / score``: near 1 when another distinct pose fits as well."""
        return self.second_score / self.score if self.score > 0.0 else 1.0


class CorrelativeMatcher:
    """Branch-and-bound matcher of a scan against a :class:`Submap`.

    Parameters
    ----------
    linear_window : half-width (m) of the square translation window.
    angular_window : half-width (rad) of the rotation window.
    levels : depth of the precomputation stack (Hess et al. use 7).
    likelihood_sigma : std (m) of the likelihood field ``exp(-d^2 / (2 sigma^2))``.
    min_score : matches at or below this score are not returned.
    exclusion : radius (m, Chebyshev) around the best peak excluded from the second search.
    point_sigma : std (m) of a point-to-wall distance, for the information matrix.
    independent_points : the information counts at most this many points as independent
        (neighbouring beams see the same wall errors).
    refine : whether to refine the branch-and-bound pose by Gauss-Newton.
    min_overlap : share of the points that must fall in the submap's observed cells; the score
        is the mean likelihood over those points only.
    """

    def __init__(
        self,
        linear_window: float = 3.0,
        angular_window: float = math.radians(30.0),
        levels: int = 7,
        likelihood_sigma: float = 0.1,
        min_score: float = 0.3,
        exclusion: float = 1.0,
        point_sigma: float = 0.05,
        independent_points: int = 10,
        refine: bool = True,
        min_overlap: float = 0.5,
    ) -> None:
        if not (linear_window > 0.0 and angular_window >= 0.0 and 1 <= levels <= 12):
            raise ValueError("windows must be positive and levels in [1, 12]")
        self.linear_window = float(linear_window)
        self.angular_window = float(angular_window)
        self.levels = int(levels)
        self.likelihood_sigma = float(likelihood_sigma)
        self.min_score = float(min_score)
        self.exclusion = float(exclusion)
        self.point_sigma = float(point_sigma)
        self.independent_points = int(independent_points)
        self.refine = refine
        self.min_overlap = float(min_overlap)

    def match(
        self,
        submap: Submap,
        points: np.ndarray,
        initial_pose: np.ndarray,
        stack: tuple[np.ndarray, np.ndarray] | None = None,
        linear_window: float | None = None,
        angular_window: float | None = None,
    ) -> MatchResult | None:
        """Search the window around ``initial_pose`` (3,, submap frame) for ``points`` (m, 2).

        ``points`` are in the scan's own frame (m). ``stack`` is the submap's
        :meth:`Submap.precomputation_stack` if the caller caches it; ``linear_window`` and
        ``angular_window`` override the half-widths (m, rad) for this call. Returns ``None``
        when no pose scores above ``min_score`` or there are no points.
        """
        start = time.perf_counter()
        points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
        points = points[np.all(np.isfinite(points), axis=1)]
        initial_pose = np.asarray(initial_pose, dtype=np.float64)
        if points.shape[0] == 0:
            return None
        if stack is None:
            stack = submap.precomputation_stack(self.likelihood_sigma, self.levels)
        resolution = submap.resolution
        window = self.linear_window if linear_window is None else float(linear_window)
        half_cells = int(math.ceil(window / resolution))
        n_offsets = 2 * half_cells + 1
        step = angular_step(resolution, float(np.hypot(points[:, 0], points[:, 1]).max()))
        angular = self.angular_window if angular_window is None else float(angular_window)
        n_half_angles = int(math.ceil(angular / step)) if angular > 0.0 else 0
        angles = initial_pose[2] + step * np.arange(-n_half_angles, n_half_angles + 1)
        likelihood, known = stack
        cells_x, cells_y = _discretize(
            points, angles, initial_pose[:2], submap, likelihood, half_cells
        )
        min_known = max(1, int(math.ceil(self.min_overlap * points.shape[0])))
        best = branch_and_bound(
            likelihood,
            known,
            cells_x,
            cells_y,
            n_offsets,
            n_offsets,
            self.min_score,
            min_known,
            _NO_EXCLUSION,
        )
        if best[0] < 0:
            return None
        angle_index, offset_x, offset_y, score = int(best[0]), int(best[1]), int(best[2]), best[3]
        radius = int(round(self.exclusion / resolution))
        exclusion = np.array([offset_x, offset_y, radius], dtype=np.int64)
        second = branch_and_bound(
            likelihood,
            known,
            cells_x,
            cells_y,
            n_offsets,
            n_offsets,
            _SECOND_PEAK_FLOOR * score,
            min_known,
            exclusion,
        )
        second_score = float(second[3]) if second[0] >= 0 else 0.0
        second_pose = None
        if second[0] >= 0:
            second_pose = np.array(
                [
                    initial_pose[0] + (int(second[1]) - half_cells) * resolution,
                    initial_pose[1] + (int(second[2]) - half_cells) * resolution,
                    angles[int(second[0])],
                ]
            )
        pose = np.array(
            [
                initial_pose[0] + (offset_x - half_cells) * resolution,
                initial_pose[1] + (offset_y - half_cells) * resolution,
                angles[angle_index],
            ]
        )
        # A peak on the window's edge is not a local maximum: the true optimum may lie outside.
        border = max(1, int(round(_BORDER_SHARE_OF_EXCLUSION * radius)))
        at_border = min(offset_x, offset_y, n_offsets - 1 - offset_x, n_offsets - 1 - offset_y)
        pose, information, inliers = self._refine(submap, points, pose)
        return MatchResult(
            pose=pose,
            score=float(score),
            second_score=second_score,
            information=information,
            inlier_fraction=inliers,
            see_through_fraction=self.see_through_fraction(submap, points, pose),
            at_border=bool(at_border < border),
            elapsed_s=time.perf_counter() - start,
            second_pose=second_pose,
        )

    def overlap(self, submap: Submap, points: np.ndarray, pose: np.ndarray) -> float:
        """Share of ``points`` (m, 2) that land in the submap's observed cells at ``pose``."""
        if points.shape[0] == 0:
            return 0.0
        cells = np.floor((transform_points(pose, points) - submap.origin) / submap.resolution)
        cols, rows = cells.astype(np.int64).T
        observed = submap.observed()
        inside = (cols >= 0) & (cols < observed.shape[1]) & (rows >= 0) & (rows < observed.shape[0])
        return float(observed[rows[inside], cols[inside]].sum() / points.shape[0])

    def see_through_fraction(self, submap: Submap, points: np.ndarray, pose: np.ndarray) -> float:
        """Share of beams that cross a submap wall well before their end point at ``pose``.

        A right match has almost none; a match shifted along a repetitive corridor sees
        through the submap's walls where its own doors are.
        """
        margin = 3.0 * self.likelihood_sigma
        crossed = see_through(
            submap.distance,
            submap.origin[0],
            submap.origin[1],
            submap.resolution,
            points,
            pose,
            margin,
            _WALL_STEPS,
        )
        return float(crossed.mean()) if crossed.size else 0.0

    def _refine(
        self, submap: Submap, points: np.ndarray, pose: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Gauss-Newton on point-to-wall distances; returns (pose, information, inlier share).

        Points farther than 3 ``likelihood_sigma`` from a wall are outliers (unmapped or moving
        things) and carry no weight.
        """
        # a little smoothing: a wall drawn from noisy returns is jagged, and its distance field
        # would have gradients along the wall that no real feature backs
        distance = ndimage.gaussian_filter(submap.distance_field(), _GRADIENT_SMOOTHING_CELLS)
        observed = submap.observed()
        cutoff = 3.0 * self.likelihood_sigma

        def inlier_terms(at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            residuals, jacobian = distance_residuals(
                distance, submap.origin[0], submap.origin[1], submap.resolution, points, at
            )
            inlier = np.isfinite(residuals) & (residuals < cutoff)
            # only points the submap saw count: past a wall's observed end the distance field
            # bends around it and would invent information along the wall
            cells = np.floor((transform_points(at, points) - submap.origin) / submap.resolution)
            cols, rows = cells.astype(np.int64).T
            inside = (cols >= 0) & (cols < observed.shape[1]) & (rows >= 0)
            inside &= rows < observed.shape[0]
            inlier[inside] &= observed[rows[inside], cols[inside]]
            inlier[~inside] = False
            return residuals[inlier], jacobian[inlier]

        start_pose = pose.copy()
        for _ in range(_REFINE_ITERATIONS if self.refine else 0):
            r, jac = inlier_terms(pose)
            if r.size < 3:
                break
            hessian = jac.T @ jac
            # one match's 3x3 system; the damping keeps it regular along a corridor
            damped = hessian + (1e-3 * np.trace(hessian) / 3.0 + 1e-9) * np.eye(3)
            update = -np.linalg.solve(damped, jac.T @ r)
            pose = pose + update
            if np.abs(update[:2]).max() < 1e-4 and abs(update[2]) < 1e-5:
                break
        if np.hypot(*(pose[:2] - start_pose[:2])) > _REFINE_MAX_SHIFT_CELLS * submap.resolution:
            pose = start_pose  # the refinement ran off; keep the exact grid optimum
        pose[2] = (pose[2] + np.pi) % (2.0 * np.pi) - np.pi
        _, jac = inlier_terms(pose)
        hessian = jac.T @ jac
        n_inliers = jac.shape[0]
        independent = min(n_inliers, self.independent_points)
        scale = independent / max(n_inliers, 1) / self.point_sigma**2
        information = scale * hessian + _INFORMATION_FLOOR * np.eye(3)
        return pose, 0.5 * (information + information.T), n_inliers / points.shape[0]


_NO_EXCLUSION = np.array([0, 0, -1], dtype=np.int64)


def _discretize(
    points: np.ndarray,
    angles: np.ndarray,
    translation: np.ndarray,
    submap: Submap,
    stack: np.ndarray,
    half_cells: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Stack cells (angles, m) of the points rotated by each angle, at the window's corner."""
    pad = stack.shape[1] - submap.distance.shape[0]
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x = c * points[None, :, 0] - s * points[None, :, 1] + translation[0]
    y = s * points[None, :, 0] + c * points[None, :, 1] + translation[1]
    cells_x = np.floor((x - submap.origin[0]) / submap.resolution).astype(np.int64)
    cells_y = np.floor((y - submap.origin[1]) / submap.resolution).astype(np.int64)
    return (
        np.ascontiguousarray(cells_x + pad - half_cells),
        np.ascontiguousarray(cells_y + pad - half_cells),
    )
