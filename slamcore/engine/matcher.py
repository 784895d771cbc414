"""Scan-to-map matching of every particle against its own tiled map.

Two matchers, selected by ``method``:

- ``"gauss_newton"`` (default): coarse-to-fine Levenberg-Marquardt on a bilinearly
  interpolated occupancy surface, computed on the fly from the tiles as a max-pyramid
  (blocks of 8, 4, 2, 1 cells by default). Sub-cell accurate, and the coarse levels widen the
  basin of convergence to a few decimetres. Kohlbrecher et al. (2011), Hector SLAM, eqs. 4-13.
- ``"hill_climb"``: GMapping's greedy search on the likelihood-field score (steps along +-x,
  +-y, +-theta, halved when nothing improves). Grisetti et al. (2007), section IV.
- ``"correlative"``: an exhaustive search of a pose grid (5 cm, 1 deg) within
  ``search_window`` on the 4-cell pyramid level, then Gauss-Newton on levels 1 and 0. Olson
  (2009), "Real-time correlative scan matching", section III. Slower; for recovery and
  tracking when the start may be far off.

Both report the same ``score`` in [0, 1]: the mean occupancy at the scoring end points that
land on mapped ground (points in unknown space are left out: new territory says nothing about
the match). :meth:`ScanMatcher.log_likelihood` (and ``log_likelihood_all`` for all particles at
once) gives the endpoint log-likelihood ``log p(z | x, m)`` of candidate poses for the improved
proposal (Grisetti et al. 2007, eqs. 9-12); by default on the same smooth occupancy surface
(``likelihood_model="surface"``), or with GMapping's nearest-occupied-cell field.

Poses are world poses of the laser (m, rad); ``points`` are (m, 2) end points of valid beams in
the laser frame (``LaserScan.points()``).

API notes (additions to the contract of docs/architecture.md, "Engine internals"):
``match_all`` returns a :class:`MatchBatch` of arrays (indexing gives a :class:`MatchResult`)
and takes an optional ``particles`` map index per pose; ``MatchResult.n_known`` counts the
scoring points on mapped ground; ``log_likelihood_all(maps, poses (N, K, 3), points)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.engine import _match_kernels as kernels
from slamcore.engine.intake import normal_space_subsample, subsample
from slamcore.engine.tilemap import TiledMapSet

__all__ = ["MatchResult", "MatchBatch", "ScanMatcher", "METHODS", "motion_prior_sigma"]

METHODS = ("gauss_newton", "hill_climb", "correlative")
LIKELIHOOD_MODELS = {"surface": kernels.MODEL_SURFACE, "field": kernels.MODEL_FIELD}


@dataclass(frozen=True, slots=True)
class MatchResult:
    """Outcome of one scan match.

    ``pose`` (3,) world laser pose (m, rad); ``score`` mean endpoint likelihood in [0, 1];
    ``hessian`` (3, 3) Gauss-Newton ``J^T J`` of the occupancy surface at ``pose`` (1/m^2,
    1/(m rad), 1/rad^2); ``covariance`` (3, 3) its Laplace approximation ``s^2 H^-1`` (a shape,
    not a calibrated uncertainty); ``n_used`` points matched; ``ok`` False when there were
    fewer than ``min_valid_beams`` points, the score is below ``min_score`` or the correction
    exceeds ``max_correction``; ``iterations`` optimizer iterations.
    """

    pose: np.ndarray
    score: float
    hessian: np.ndarray
    covariance: np.ndarray
    n_used: int
    ok: bool
    iterations: int
    n_known: int = 0


@dataclass(frozen=True, slots=True)
class MatchBatch:
    """Results of :meth:`ScanMatcher.match_all` as arrays; index it for a :class:`MatchResult`."""

    poses: np.ndarray  # (N, 3)
    scores: np.ndarray  # (N,)
    hessians: np.ndarray  # (N, 3, 3)
    covariances: np.ndarray  # (N, 3, 3)
    n_used: int
    ok: np.ndarray  # (N,) bool
    iterations: np.ndarray  # (N,) int
    n_known: np.ndarray  # (N,) int: scoring points that landed on mapped ground

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def __getitem__(self, i: int) -> MatchResult:
        return MatchResult(
            self.poses[i].copy(), float(self.scores[i]), self.hessians[i].copy(),
            self.covariances[i].copy(), self.n_used, bool(self.ok[i]), int(self.iterations[i]),
            int(self.n_known[i]),
        )  # fmt: skip

    def __iter__(self):
        return (self[i] for i in range(len(self)))


class ScanMatcher:
    """Scan matcher over :class:`TiledMapSet` maps.

    Keyword names and defaults are those of :class:`slamcore.engine.config.MatcherConfig`
    (GMapping's names: ``sigma``, ``kernel_size``, ``lstep``, ``astep``, ``iterations``).

    Parameters
    ----------
    method : ``"gauss_newton"``, ``"hill_climb"`` or ``"correlative"``.
    levels : Gauss-Newton pyramid levels; level k uses blocks of 2^k cells, coarse first.
    max_iterations : Gauss-Newton iterations per level.
    max_match_points : end points used to optimize (evenly subsampled; 0 = all).
    max_score_points : end points used for the score and the log-likelihood (0 = all).
    sampling : how those are picked: ``even`` (evenly over the scan) or ``normal_space`` (the
        same number per surface-normal direction, Rusinkiewicz and Levoy 2001).
    degenerate_ratio : > 0: the coarse Gauss-Newton levels take no step along the translation
        direction that the scan does not constrain (the finest level's Hessian eigenvalue ratio
        at the start at most this: a corridor's axis), so the match keeps the start (odometry)
        there up to the finest level's settling within a cell (Zhang et al. 2016).
    likelihood_model : ``"surface"`` (default; d = (1 - M) x block size on the occupancy
        surface of ``likelihood_level``: smooth, sub-cell) or ``"field"`` (d = distance to the
        nearest occupied cell centre within ``kernel_size``, GMapping's; snaps to cell
        centres).
    sigma : std. dev. of the endpoint model (m).
    likelihood_level : pyramid level of the surface model (0 = cells; 1..3 = 2^k blocks).
    kernel_size : half size of the nearest-occupied search square (cells).
    likelihood_max_distance : cap on the endpoint distance (m); also the value when no occupied
        cell is within reach. Default: the surface block size, or ``(window + 1) resolution``
        for the field.
    occupied_log_odds : a cell is occupied above this log-odds (0 = probability 0.5).
    min_valid_beams : fewer points than this -> ``ok`` False, pose unchanged; fewer scoring
        points on mapped ground than this -> ``ok`` False.
    min_score : a match scoring below this is not ``ok``. The score is the mean occupancy
        (0..1) at the end points that land on mapped ground; right matches on Intel's young
        map score 0.12 / 0.31 (5th percentile / median), wrong ones overlap that range, so the
        threshold only rejects clear failures (see docs/benchmarks.md).
    max_correction : (m, rad) a match moving farther than this from the start is not ``ok``.
    prior_sigma : (m, rad) weak Gauss-Newton prior toward the start pose, per point and block
        cell: keeps directions the scan does not constrain (a corridor's axis) near the
        odometry guess. Sigmas of 0.5 or less cost accuracy (docs/benchmarks.md); (0, 0)
        disables it.
    lstep, astep : first step of the hill climber (m, rad).
    iterations : step halvings of the hill climber; hill_max_iterations caps its moves.
    search_window : (m, rad) half windows of the correlative search.
    parallel : match particles on numba's threads (prange); the results are identical. Off by
        default: the engine runs one session per thread and the server several sessions, so
        kernels stay single-threaded unless a deployment has cores to spare (not timed yet).
    """

    def __init__(
        self,
        method: str = "gauss_newton",
        levels: int = 4,
        max_iterations: int = 8,
        max_match_points: int = 120,
        max_score_points: int = 90,
        sampling: str = "even",
        degenerate_ratio: float = 0.0,
        likelihood_model: str = "surface",
        sigma: float = 0.05,
        likelihood_level: int = 0,
        kernel_size: int = 1,
        likelihood_max_distance: float | None = None,
        occupied_log_odds: float = 0.0,
        min_valid_beams: int = 10,
        min_score: float = 0.05,
        max_correction: tuple[float, float] = (1.0, 0.5),
        prior_sigma: tuple[float, float] = (2.0, 2.0),
        lstep: float = 0.05,
        astep: float = 0.05,
        iterations: int = 6,
        hill_max_iterations: int = 100,
        search_window: tuple[float, float] = (0.15, 0.07),
        parallel: bool = False,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if levels < 1 or levels > 4:
            raise ValueError("levels must be 1..4 (blocks of 1 to 8 cells)")
        if likelihood_model not in LIKELIHOOD_MODELS:
            raise ValueError(f"likelihood_model must be one of {tuple(LIKELIHOOD_MODELS)}")
        if sigma <= 0.0 or kernel_size < 0:
            raise ValueError("sigma must be > 0 and kernel_size >= 0")
        if not 0 <= likelihood_level <= 3:
            raise ValueError("likelihood_level must be 0..3")
        self.method = method
        self.levels = int(levels)
        self.max_iterations = int(max_iterations)
        self.max_match_points = int(max_match_points)
        self.max_score_points = int(max_score_points)
        if sampling not in ("even", "normal_space"):
            raise ValueError(f"sampling must be 'even' or 'normal_space', got {sampling!r}")
        self.sampling = sampling
        if not 0.0 <= degenerate_ratio < 1.0:
            raise ValueError(f"degenerate_ratio must be in [0, 1), got {degenerate_ratio}")
        self.degenerate_ratio = float(degenerate_ratio)
        self.likelihood_model = likelihood_model
        self.sigma = float(sigma)
        self.likelihood_level = int(likelihood_level)
        self.kernel_size = int(kernel_size)
        self.likelihood_max_distance = likelihood_max_distance
        self.occupied_log_odds = float(occupied_log_odds)
        self.min_valid_beams = int(min_valid_beams)
        self.min_score = float(min_score)
        self.max_correction = (float(max_correction[0]), float(max_correction[1]))
        self.prior_sigma = (float(prior_sigma[0]), float(prior_sigma[1]))
        self.lstep = float(lstep)
        self.astep = float(astep)
        self.iterations = int(iterations)
        self.hill_max_iterations = int(hill_max_iterations)
        self.search_window = (float(search_window[0]), float(search_window[1]))
        self.parallel = bool(parallel)
        self._levels = np.arange(self.levels - 1, -1, -1, dtype=np.int64)
        self._model = LIKELIHOOD_MODELS[likelihood_model]

    # ------------------------------------------------------------------ public
    def match(
        self, maps: TiledMapSet, particle: int, initial_pose: np.ndarray, points: np.ndarray
    ) -> MatchResult:
        """Match ``points`` (m, 2, laser frame) against ``particle``'s map from ``initial_pose``."""
        pose = np.asarray(initial_pose, dtype=np.float64).reshape(1, 3)
        return self.match_all(maps, pose, points, particles=np.array([particle]))[0]

    def match_all(
        self,
        maps: TiledMapSet,
        initial_poses: np.ndarray,
        points: np.ndarray,
        particles: np.ndarray | None = None,
        prior_covariance: np.ndarray | None = None,
        prior_scale: float = 1.0,
        prior_gate: float = 1.0,
    ) -> MatchBatch:
        """Match ``initial_poses[i]`` against the map of particle ``particles[i]`` (default i).

        One numba call for all particles (a prange over them with ``parallel=True``).
        ``prior_covariance`` (3, 3), the motion model's covariance around the start poses,
        adds that Gaussian (times ``prior_scale``) as a prior along the scan's weak axis: a
        maximum a posteriori match where the scan does not constrain the pose, gated by
        ``prior_gate`` on the Hessian's eigenvalue ratio (:func:`motion_prior_sigma`).
        """
        poses0 = np.ascontiguousarray(initial_poses, dtype=np.float64)
        if poses0.ndim != 2 or poses0.shape[1] != 3:
            raise ValueError(f"initial_poses must be (N, 3), got {poses0.shape}")
        n = poses0.shape[0]
        particles = _particle_indices(particles, n, maps, "initial_poses")
        valid = self._valid_points(points)
        if valid.shape[0] < max(self.min_valid_beams, 1) or n == 0:
            unknown = np.tile(np.eye(3) * 1e6, (n, 1, 1))
            return MatchBatch(
                poses0.copy(), np.zeros(n), np.zeros((n, 3, 3)), unknown, int(valid.shape[0]),
                np.zeros(n, dtype=bool), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64),
            )  # fmt: skip
        match_points = self._subsample(valid, self.max_match_points)
        score_points = self._subsample(valid, self.max_score_points)
        axis_sigma, axis_gate = 0.0, 0.0
        if prior_covariance is not None and prior_scale > 0.0 and prior_gate > 0.0:
            axis_sigma, _ = motion_prior_sigma(
                prior_covariance, match_points.shape[0], score_points.shape[0],
                self.sigma, maps.resolution, prior_scale,
            )  # fmt: skip
            axis_gate = float(prior_gate)
        pool, pyramid, tables, base_x, base_y, tile_shift = maps.kernel_view()
        out_poses = np.empty((n, 3))
        out_hessians = np.empty((n, 3, 3))
        out_scores = np.empty(n)
        out_iterations = np.empty(n, dtype=np.int64)
        out_known = np.empty(n, dtype=np.int64)
        is_hill = self.method == "hill_climb"
        method = {
            "gauss_newton": kernels.METHOD_GAUSS_NEWTON,
            "hill_climb": kernels.METHOD_HILL_CLIMB,
            "correlative": kernels.METHOD_CORRELATIVE,
        }[self.method]
        steps = (self.lstep, self.astep) if is_hill else self.search_window
        kernel = kernels.match_particles_parallel if self.parallel else kernels.match_particles
        kernel(
            pool, pyramid, tables, particles, base_x, base_y, tile_shift, maps.resolution,
            poses0, match_points, score_points, method, self._levels,
            self.hill_max_iterations if is_hill else self.max_iterations, self.prior_sigma[0],
            self.prior_sigma[1], axis_sigma, axis_gate, self.degenerate_ratio, self._model,
            self.kernel_size,
            self.occupied_log_odds, self.sigma, self._max_distance(maps), steps[0],
            steps[1],
            self.iterations, out_poses, out_hessians, out_scores, out_iterations,
            out_known,
        )  # fmt: skip
        covariances = _laplace_covariances(out_hessians, match_points.shape[0])
        moved = out_poses - poses0
        moved[:, 2] = (moved[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
        within = (np.hypot(moved[:, 0], moved[:, 1]) <= self.max_correction[0]) & (
            np.abs(moved[:, 2]) <= self.max_correction[1]
        )
        ok = within & (out_scores >= self.min_score) & (out_known >= self.min_valid_beams)
        return MatchBatch(
            out_poses, out_scores, out_hessians, covariances, int(match_points.shape[0]), ok,
            out_iterations, out_known,
        )  # fmt: skip

    def log_likelihood(
        self, maps: TiledMapSet, particle: int, poses: np.ndarray, points: np.ndarray
    ) -> np.ndarray:
        """Float64 (K,) endpoint log-likelihood ``log p(z | x_k, m)`` of candidate laser poses.

        Sum over up to ``max_score_points`` end points of ``-min(d, d_max)^2 / (2 sigma^2)``
        (up to a constant). Grisetti et al. 2007, eqs. 9-12 use it to weigh the K samples
        around the match. No valid points gives zeros (a flat likelihood).
        """
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 3:
            raise ValueError(f"poses must be (K, 3), got {poses.shape}")
        if not 0 <= particle < maps.n_particles:
            raise IndexError(f"particle {particle} out of range")
        valid = self._valid_points(points)
        if valid.shape[0] == 0:
            return np.zeros(poses.shape[0])
        score_points = self._subsample(valid, self.max_score_points)
        pool, pyramid, tables, base_x, base_y, tile_shift = maps.kernel_view()
        return kernels.log_likelihoods(
            pool, pyramid, tables[particle], base_x, base_y, tile_shift, maps.resolution, poses,
            score_points, self._model, self.likelihood_level, self.kernel_size,
            self.occupied_log_odds, self.sigma, self._max_distance(maps),
        )  # fmt: skip

    def log_likelihood_all(
        self,
        maps: TiledMapSet,
        poses: np.ndarray,
        points: np.ndarray,
        particles: np.ndarray | None = None,
    ) -> np.ndarray:
        """Float64 (N, K) :meth:`log_likelihood` of ``poses[i]`` (N, K, 3) against the map of
        particle ``particles[i]`` (default i), in one numba call."""
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        if poses.ndim != 3 or poses.shape[2] != 3:
            raise ValueError(f"poses must be (N, K, 3), got {poses.shape}")
        n = poses.shape[0]
        particles = _particle_indices(particles, n, maps, "poses")
        valid = self._valid_points(points)
        if valid.shape[0] == 0 or n == 0:
            return np.zeros(poses.shape[:2])
        score_points = self._subsample(valid, self.max_score_points)
        pool, pyramid, tables, base_x, base_y, tile_shift = maps.kernel_view()
        return kernels.log_likelihoods_all(
            pool, pyramid, tables, particles, base_x, base_y, tile_shift, maps.resolution, poses,
            score_points, self._model, self.likelihood_level, self.kernel_size,
            self.occupied_log_odds, self.sigma, self._max_distance(maps),
        )  # fmt: skip

    # ------------------------------------------------------------------ internals
    def _subsample(self, points: np.ndarray, limit: int) -> np.ndarray:
        if self.sampling == "normal_space":
            return normal_space_subsample(points, limit)
        return subsample(points, limit)

    def _max_distance(self, maps: TiledMapSet) -> float:
        if self.likelihood_max_distance is not None:
            return float(self.likelihood_max_distance)
        if self.likelihood_model == "surface":
            return (1 << self.likelihood_level) * maps.resolution
        return (self.kernel_size + 1) * maps.resolution

    @staticmethod
    def _valid_points(points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        if points.size == 0:
            return np.zeros((0, 2))
        if points.ndim != 2 or points.shape[1] != 2:
            raise ValueError(f"points must be (m, 2), got {points.shape}")
        if np.isfinite(points).all():
            return np.ascontiguousarray(points)
        return np.ascontiguousarray(points[np.isfinite(points).all(axis=1)])


def motion_prior_sigma(
    covariance: np.ndarray,
    n_match_points: int,
    n_score_points: int,
    sigma: float,
    resolution: float,
    scale: float = 1.0,
) -> tuple[float, float]:
    """The matcher's ``prior_sigma`` that makes its cost the negative log-posterior.

    The match minimizes ``C = sum (1 - M)^2`` over ``n_match_points`` end points; the scan
    log-likelihood that weighs the particles is ``-sum d^2 / (2 sigma^2)`` with
    ``d = (1 - M) resolution`` over ``n_score_points``. Adding the odometry motion prior
    ``N(x_odo, covariance)`` (3, 3) to that likelihood and dividing by the factor of ``C`` gives
    ``C + w (x - x_odo)^T Sigma^-1 (x - x_odo)`` with
    ``w = scale (n_match / n_score) (sigma / resolution)^2``; the kernel's weight is
    ``n_match / prior_sigma^2`` per axis, hence the result. Translation takes the larger sigma
    of the covariance's (x, y) block, so the prior is never stronger than the motion model in
    any direction. ``scale`` > 1 trusts the odometry more, < 1 less.

    Without it the match is maximum likelihood: along a corridor, where the scan says nothing,
    the weak fixed prior lets the match drift, and it does, backwards, by about 2.5 % of every
    step in the simulated corridor (docs/benchmarks.md, issue 5). The matcher applies it along
    the weak axis only: on Intel, an isotropic prior of this size broke one seed's map.
    """
    cov = np.asarray(covariance, dtype=np.float64)
    var_xy = float(np.linalg.eigvalsh(cov[:2, :2])[-1])
    var_theta = float(cov[2, 2])
    weight = scale * (n_match_points / max(n_score_points, 1)) * (sigma / resolution) ** 2
    sigma_xy = math.sqrt(n_match_points * var_xy / weight)
    sigma_theta = math.sqrt(n_match_points * var_theta / weight)
    return sigma_xy, sigma_theta


def _laplace_covariances(hessians: np.ndarray, n_points: int) -> np.ndarray:
    """``s^2 (H + eps I)^-1`` per match, ``s^2`` a nominal per-point residual variance."""
    residual_variance = 0.1  # (1 - M)^2 of a point on a well-observed wall, roughly
    eps = 1e-6 * np.maximum(np.trace(hessians, axis1=1, axis2=2), 1.0)
    regular = hessians + eps[:, None, None] * np.eye(3)
    return residual_variance * np.linalg.inv(regular)


def _particle_indices(particles, n: int, maps, poses_name: str) -> np.ndarray:
    """Checked int64 (n,) particle indices: ``particles``, or 0..n-1 when None."""
    if particles is None:
        particles = np.arange(n, dtype=np.int64)
    particles = np.ascontiguousarray(particles, dtype=np.int64).ravel()
    if particles.shape[0] != n:
        raise ValueError(f"particles and {poses_name} differ in length")
    if n and (particles.min() < 0 or particles.max() >= maps.n_particles):
        raise ValueError("particle index out of range")
    return particles
