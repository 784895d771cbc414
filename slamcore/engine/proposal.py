"""The improved proposal of Grisetti, Stachniss and Burgard (2007), section III.

For every particle ``i`` with previous pose ``x_{t-1}`` and odometry increment ``u``:

1. predict: ``x'_i = x_{t-1} (+) u`` (the odometry applied to the particle's pose),
2. match: scan-match from ``x'_i`` against the particle's own map -> mode ``x^_i``,
3. (optional) refine the modes with a pluggable hook (particle-swarm refinement),
4. sample ``K`` poses ``x_j`` on a small grid around ``x^_i`` and weigh them by
   ``p(z | m, x_j) p(x_j | x_{t-1}, u)`` (eqs. 9-11; the score hook may reshape the scan term),
5. fit ``mu_i`` and ``Sigma_i`` (eqs. 10-11) and draw the new pose from ``N(mu_i, Sigma_i)``,
6. weight update ``w_i <- w_i * eta_i`` with ``eta_i = sum_j p(z|m,x_j) p(x_j|x_{t-1},u)``
   (eqs. 12 and 20), here ``* dV`` so that ``eta`` approximates the integral it stands for.

When the match fails (too few usable beams, or a score below ``min_score``) the particle takes
a sample of the motion model ``p(x_t | x_{t-1}, u)`` instead and is weighed by the observation
likelihood there (the plain SIR step); the count and reasons are reported in the diagnostics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from slamcore.engine.motion import OdometryIncrement, OdometryMotionModel
from slamcore.geometry import wrap_angles

__all__ = [
    "MatchObserver",
    "Refiner",
    "ScoreWeighting",
    "ScoreContext",
    "ProposalResult",
    "ImprovedProposal",
    "sample_grid",
    "fit_gaussian",
    "log_sum_exp",
]

Fitness = Callable[[np.ndarray], np.ndarray]
Refiner = Callable[[np.ndarray, Fitness, np.random.Generator], np.ndarray]
"""``refine(modes (N, 3), fitness, rng) -> poses (N, 3)``; ``fitness(poses (N, 3)) -> (N,)``
is the log-likelihood of pose ``i`` against particle ``i``'s map (higher is better)."""


@dataclass(frozen=True)
class ScoreContext:
    """What a score-weighting hook may look at: the scan and the particles' predictions."""

    points: np.ndarray  # (m, 2) scan end points in the base frame, m
    predicted_poses: np.ndarray  # (N, 3) odometry predictions x_{t-1} (+) u (match start)
    predicted_log_likelihood: np.ndarray  # (N,) scan log-likelihood at the predictions
    modes: np.ndarray  # (N, 3) scan-match results (after refinement)


ScoreWeighting = Callable[[np.ndarray, ScoreContext], np.ndarray]
"""``weigh(log_likelihood (N, K), context) -> (N, K)``: reshape the scan term of the proposal
(degradation-aware weighting hooks in here)."""


class MatchObserver(Protocol):
    """Sees every scan match of the proposal (a degradation detector reads the Hessians)."""

    def observe(self, starts: np.ndarray, batch, n_score_points: int) -> None:
        """``starts`` (N, 3) the match start poses, ``batch`` the matcher's
        :class:`slamcore.engine.matcher.MatchBatch`, ``n_score_points`` the end points scored."""
        ...


@dataclass
class ProposalResult:
    poses: np.ndarray  # (N, 3) drawn poses
    log_weight_increment: np.ndarray  # (N,) log eta_i (already divided by the gain)
    match_scores: np.ndarray  # (N,) matcher scores
    matched: np.ndarray  # (N,) bool: improved proposal used (False = motion fallback)
    covariances: np.ndarray  # (N, 3, 3) fitted proposal covariances
    means: np.ndarray  # (N, 3) proposal means mu_i (= poses where the motion model was used)
    diagnostics: dict[str, object] = field(default_factory=dict)


def sample_grid(samples_per_axis: int, xy_step: float, theta_step: float) -> np.ndarray:
    """Offsets (K, 3) of a centred ``s x s x s`` grid, ``K = s**3`` (x, y in m, theta in rad)."""
    half = (samples_per_axis - 1) / 2.0
    ticks = np.arange(samples_per_axis, dtype=np.float64) - half
    gx, gy, gt = np.meshgrid(ticks * xy_step, ticks * xy_step, ticks * theta_step, indexing="ij")
    return np.column_stack((gx.ravel(), gy.ravel(), gt.ravel()))


def log_sum_exp(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """``log(sum(exp(values)))`` along ``axis``, stable; all ``-inf`` gives ``-inf``."""
    peak = np.max(values, axis=axis, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        total = np.log(np.sum(np.exp(values - peak), axis=axis))
    return total + np.squeeze(peak, axis=axis)


def fit_gaussian(
    centres: np.ndarray, offsets: np.ndarray, log_target: np.ndarray, floor: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (N, 3) and covariance (N, 3, 3) of ``centres[:, None] + offsets``.

    ``log_target`` (N, K) are the unnormalized log-weights of the samples; ``floor`` (3,) are
    the smallest standard deviations kept (the grid cannot resolve a narrower peak).

    Notes
    -----
    Grisetti et al. 2007, eqs. 10 and 11.
    """
    weights = np.exp(log_target - np.max(log_target, axis=1, keepdims=True))
    weights /= weights.sum(axis=1, keepdims=True)
    mean_offset = weights @ offsets
    spread = offsets[None, :, :] - mean_offset[:, None, :]
    cov = np.einsum("nk,nki,nkj->nij", weights, spread, spread)
    cov += np.diag(floor**2)[None, :, :]
    mean = centres + mean_offset
    mean[:, 2] = wrap_angles(mean[:, 2])
    return mean, cov


class ImprovedProposal:
    """Scan-match-based proposal with a Gaussian fit and the ``eta`` weight update.

    Parameters
    ----------
    motion : the odometry motion model (prior and fallback).
    matcher : scan matcher with ``match_all`` and ``log_likelihood`` (``slamcore.engine.matcher``).
    offsets : (K, 3) sample grid around the mode, see :func:`sample_grid`.
    min_sigma : (3,) floors of the fitted proposal sigmas (m, m, rad).
    likelihood_gain : weights use ``log eta / likelihood_gain`` (GMapping's ogain).
    min_score : matcher score below which the motion model is used instead.
    min_points : fewer usable scan points than this skip matching.
    refine, score_weighting : optional hooks (see :data:`Refiner`, :data:`ScoreWeighting`).
    prior_scale : optional hook: the motion prior's scale for the next match (overrides the
        fixed ``motion_prior_scale``, the gate is then 1; the ``prior`` degradation
        compensation gives one).
    match_observers : each is told of every scan match, in order (:class:`MatchObserver`).
    motion_prior_scale : > 0 matches with the motion model as a prior along the scan's weak
        axis, times this (a maximum a posteriori match where the scan is degenerate, see
        :func:`slamcore.engine.matcher.motion_prior_sigma`); 0 keeps the matcher's weak fixed
        prior only (a maximum likelihood match).
    motion_prior_gate : the weak axis gets the prior when the translational Hessian's
        ``lambda_min / lambda_max`` is below this (fully below half of it).
    """

    def __init__(
        self,
        motion: OdometryMotionModel,
        matcher,
        offsets: np.ndarray,
        min_sigma: np.ndarray,
        likelihood_gain: float = 3.0,
        min_score: float = 0.0,
        min_points: int = 10,
        refine: Refiner | None = None,
        score_weighting: ScoreWeighting | None = None,
        prior_scale: Callable[[], float] | None = None,
        match_observers: Sequence[MatchObserver] = (),
        motion_prior_scale: float = 0.0,
        motion_prior_gate: float = 1.0,
    ) -> None:
        self.motion = motion
        self.matcher = matcher
        self.offsets = np.ascontiguousarray(offsets, dtype=np.float64)
        self.min_sigma = np.asarray(min_sigma, dtype=np.float64)
        self.likelihood_gain = likelihood_gain
        self.min_score = min_score
        self.min_points = min_points
        self.refine = refine
        self.score_weighting = score_weighting
        self.motion_prior_scale = float(motion_prior_scale)
        self.motion_prior_gate = float(motion_prior_gate)
        self.prior_scale = prior_scale
        self.match_observers = tuple(match_observers)
        self.log_cell_volume = float(np.log(_grid_cell_volume(self.offsets)))

    def propose(
        self,
        maps,
        poses: np.ndarray,
        u: OdometryIncrement,
        points: np.ndarray,
        rng: np.random.Generator,
    ) -> ProposalResult:
        """Draw the particles' new poses (N, 3) from the improved proposal; see module notes."""
        n = poses.shape[0]
        # 1. predict with the motion model: x'_t = x_{t-1} (+) u starts the match, a draw from
        #    the motion model is the fallback
        predicted = self.motion.sample(poses, u, rng)
        if points.shape[0] < self.min_points:
            return self._fallback_all(maps, poses, predicted, u, points, "too_few_points")
        # 2. scan-match every particle against its own map
        expected = self.motion.predict(poses, u)
        scale = self.motion_prior_scale if self.prior_scale is None else self.prior_scale()
        gate = self.motion_prior_gate if self.prior_scale is None else 1.0
        prior = self.motion.local_covariance(u) if scale > 0.0 else None
        modes, scores, ok = self._match(maps, expected, points, prior, scale, gate)
        # 3. optional refinement of the modes (APSO hooks in here)
        if self.refine is not None:
            modes = np.asarray(
                self.refine(
                    modes, lambda p: self.log_likelihood(maps, p[:, None], points)[:, 0], rng
                )
            )
        ok &= scores >= self.min_score
        predicted_ll = np.zeros(n)  # scan log-likelihood of the motion-model draws (fallback)
        if not ok.all():
            failed = np.flatnonzero(~ok)
            predicted_ll[failed] = self._log_likelihood_of(maps, failed, predicted, points)
        # 4. K samples around each mode, weighed by likelihood x motion prior
        log_target = self._log_target(maps, modes, expected, poses, u, points)
        # 5. fit the Gaussian and draw from it
        mean, cov = fit_gaussian(modes, self.offsets, log_target, self.min_sigma)
        drawn = mean + np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.standard_normal((n, 3)))
        drawn[:, 2] = wrap_angles(drawn[:, 2])
        # 6. weight update with eta
        log_eta = log_sum_exp(log_target, axis=1) + self.log_cell_volume
        increment = log_eta / self.likelihood_gain
        new_poses = np.where(ok[:, None], drawn, predicted)
        if not ok.all():
            increment = np.where(ok, increment, predicted_ll / self.likelihood_gain)
        return ProposalResult(
            poses=new_poses,
            log_weight_increment=increment,
            match_scores=scores,
            matched=ok,
            covariances=cov,
            means=np.where(ok[:, None], mean, predicted),
            diagnostics={
                "proposal_fallbacks": int(n - ok.sum()),
                "fallback_reason": None if ok.all() else "match_failed",
            },
        )

    def log_likelihood(self, maps, poses: np.ndarray, points: np.ndarray, particles=None):
        """Scan log-likelihood (N, K) of poses (N, K, 3), row ``i`` against the map of particle
        ``particles[i]`` (default ``i``)."""
        particles = np.arange(poses.shape[0]) if particles is None else np.asarray(particles)
        batch = getattr(self.matcher, "log_likelihood_all", None)
        if batch is not None:
            return np.asarray(batch(maps, poses, points, particles=particles), dtype=np.float64)
        rows = [
            self.matcher.log_likelihood(maps, int(p), poses[i], points)
            for i, p in enumerate(particles)
        ]
        return np.stack(rows).astype(np.float64)

    def _log_target(self, maps, modes, expected, poses, u, points) -> np.ndarray:
        """``log p(z | m, x_j) + log p(x_j | x_{t-1}, u)`` (N, K) of the grid around ``modes``."""
        candidates = modes[:, None, :] + self.offsets[None, :, :]
        candidates[..., 2] = wrap_angles(candidates[..., 2])
        scan_term = self.log_likelihood(maps, candidates, points)
        if self.score_weighting is not None:
            at_odometry = self.log_likelihood(maps, expected[:, None, :], points)[:, 0]
            context = ScoreContext(points, expected, at_odometry, modes)
            scan_term = np.asarray(self.score_weighting(scan_term, context), dtype=np.float64)
        return scan_term + self.motion.log_density(candidates, poses, u)

    def _log_likelihood_of(self, maps, particles: np.ndarray, poses: np.ndarray, points):
        """Log-likelihood (len(particles),) of ``poses[i]`` against the map of each listed i."""
        return np.array(
            [
                self.matcher.log_likelihood(maps, int(i), poses[i : i + 1], points)[0]
                for i in particles
            ]
        )

    def _match(self, maps, predicted, points, prior=None, scale: float = 0.0, gate: float = 1.0):
        if prior is None:
            results = self.matcher.match_all(maps, predicted, points)
        else:
            results = self.matcher.match_all(
                maps,
                predicted,
                points,
                prior_covariance=prior,
                prior_scale=scale,
                prior_gate=gate,
            )
        if self.match_observers:
            n_score_points = self._n_score_points(points)
            for observer in self.match_observers:
                observer.observe(predicted, results, n_score_points)
        if hasattr(results, "poses"):  # a MatchBatch: arrays already
            return (
                np.array(results.poses, dtype=np.float64),
                np.array(results.scores, dtype=np.float64),
                np.array(results.ok, dtype=bool),
            )
        modes = np.array([r.pose for r in results], dtype=np.float64).reshape(-1, 3)
        scores = np.array([r.score for r in results], dtype=np.float64)
        ok = np.array([bool(r.ok) for r in results], dtype=bool)
        return modes, scores, ok

    def _n_score_points(self, points: np.ndarray) -> int:
        """How many of ``points`` the matcher scores: the finite ones, at most its limit."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        n_valid = int(np.count_nonzero(np.all(np.isfinite(points), axis=1)))
        limit = int(getattr(self.matcher, "max_score_points", 0) or 0)
        return min(n_valid, limit) if limit else n_valid

    def _fallback_all(self, maps, poses, predicted, u, points, reason: str) -> ProposalResult:
        n = poses.shape[0]
        if points.shape[0] > 0:
            increment = self.log_likelihood(maps, predicted[:, None, :], points)[:, 0]
            increment = increment / self.likelihood_gain
        else:
            increment = np.zeros(n)
        cov = np.broadcast_to(self.motion.local_covariance(u), (n, 3, 3)).copy()
        return ProposalResult(
            poses=predicted,
            log_weight_increment=increment,
            match_scores=np.zeros(n),
            matched=np.zeros(n, dtype=bool),
            covariances=cov,
            means=predicted,
            diagnostics={"proposal_fallbacks": n, "fallback_reason": reason},
        )


def _grid_cell_volume(offsets: np.ndarray) -> float:
    """Volume per sample of the grid (m^2 rad); 1 for a single-sample grid."""
    volume = 1.0
    for axis in range(3):
        ticks = np.unique(offsets[:, axis])
        if ticks.size > 1:
            volume *= float(np.min(np.diff(ticks)))
    return volume
