"""The seed papers' filter variants as switchable engine options (issue 5).

- resampling (``filter.resampling``, built by :mod:`slamcore.engine.build`): ``systematic``
  (GMapping), ``truncated`` (H-truncation, corrected) or ``truncated_faithful`` (multi-sensor
  fusion RBPF paper, section 3.2, as published);
- ``apso``: adaptive particle swarm refinement of the scan-match modes (improved Gmapping,
  eqs. 15-17), and with ``at_resampling`` also of the resampled poses (the paper introduces
  "APSO in the resampling process to optimize particle diversity" without saying how; here the
  swarm starts from the resampled set, copies of one parent get their own random velocities,
  and each particle keeps its personal best, so a copy only moves where the scan fits better);
- ``degradation``: a detector of degraded (corridor-like) geometry, ``mlp`` (particle-cloud MLP,
  corrected normalization), ``mlp_faithful`` (per-axis z-score, as published) or ``hessian``
  (eigenvalues of the scan matcher's Gauss-Newton Hessian); ``off`` disables compensation;
- ``compensation``: what the degree ``c`` does (adaptive compensation paper, Algorithm 2):
  ``faithful`` is Algorithm 2 as written: the initial (odometry) pose keeps its plain score
  (line 4) while the scan-matched pose's score is multiplied by ``phi(c)`` (line 10), so the
  match is kept only when ``phi * s_match > s_odometry``; ``tempered`` multiplies every
  candidate's scan log-likelihood of the proposal by ``phi(c)``; ``corrected`` moves each
  particle's correction back towards its odometry prediction along the degenerate direction,
  keeping the share ``min(phi(c), 1)`` of it; ``prior`` makes the next scan match a maximum a
  posteriori one, with the odometry motion model as its prior, weighted by
  ``prior_scale * (1 - phi(c)) / (1 - phi(1))`` (0 for ``c <= 0.5``, ``prior_scale`` at
  ``c = 1``), ``c`` the degree of the previous update (:class:`DegradationPrior`).

Why a corrected compensation
----------------------------
Multiplying every candidate of one scan match by the same ``phi`` cannot change the arg-max.
In this engine the scan term is a log-likelihood, so ``phi * log p`` (``tempered``) is a
likelihood *temperature*: the chosen mode stays, the proposal widens and the particle weights
flatten when ``phi < 1``. Shrinking the gain over the odometry pose
(:func:`slamcore.degradation.corrected_scores`) is an affine map of each row, so it cannot move
the arg-max either. Algorithm 2 as written does change the choice, because its initial score is
not scaled: but it is all or nothing, and it also throws away the well-constrained direction
(across a corridor) together with the degenerate one. ``corrected`` acts on the pose instead:
along the weak eigenvector of the match (the corridor axis) the correction
``mode - prediction`` is shrunk by ``min(phi(c), 1)``; across it the scan keeps full authority.
The score ``s`` of Algorithm 2 is the per-point endpoint likelihood; here it is the geometric
mean ``exp(log p / m)`` of the ``m`` scored end points.

Measured (docs/benchmarks.md, ablation v2, 30 particles, 5 seeds): ``prior`` with the Hessian
detector is the best variant in the simulated corridors (straight 0.126 m, ring 0.134 m ATE,
against 0.248 / 0.363 m for the baseline) and in the hospital ward, and neutral on Intel at 30
particles; at 10 to 15 particles on Intel it breaks more maps than the baseline. ``faithful``
helps in the straight corridor but loses the ring (the detector calls the whole ring degraded,
so every match is dropped for odometry and the loop never closes).

:func:`build_hooks` makes the hooks of a :class:`VariantsConfig`; :mod:`slamcore.engine.build`
hands them to the proposal and the engine, with the
:class:`slamcore.degradation.DegradationMonitor` as the proposal's match observer (the
detectors need the matcher's Hessians and the start poses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.degradation.compensation import phi
from slamcore.degradation.monitor import DegradationMonitor
from slamcore.engine.apso import ApsoRefiner
from slamcore.engine.config import VariantsConfig
from slamcore.engine.proposal import Refiner, ScoreWeighting
from slamcore.geometry import wrap_angles

__all__ = [
    "DegradationPrior",
    "OdometryAcceptance",
    "OdometryPreference",
    "PhiWeighting",
    "RefinerChain",
    "VariantHooks",
    "build_hooks",
]


class OdometryPreference:
    """Refine hook (corrected compensation): shrink the correction along the weak axis.

    ``mode' = start + (I - (1 - k) a a^T) (mode - start)`` in x, y with ``k = min(phi(c), 1)``
    and ``a`` the weak axis; heading is kept from the match.
    """

    def __init__(self, monitor: DegradationMonitor) -> None:
        self.monitor = monitor

    def __call__(self, modes: np.ndarray, fitness, rng: np.random.Generator) -> np.ndarray:
        monitor = self.monitor
        if monitor.starts is None or monitor.degrees.shape[0] != modes.shape[0]:
            return modes
        keep = np.minimum(phi(monitor.degrees), 1.0)
        correction = modes[:, :2] - monitor.starts[:, :2]
        along = np.sum(correction * monitor.axes, axis=1)
        out = np.array(modes, dtype=np.float64, copy=True)
        out[:, :2] -= ((1.0 - keep) * along)[:, None] * monitor.axes
        out[:, 2] = wrap_angles(out[:, 2])
        return out


class OdometryAcceptance:
    """Refine hook (faithful compensation, Algorithm 2 as written): keep a match only when
    ``phi(c) * s_match > s_odometry``, else fall back to the odometry prediction.

    ``s = exp(log p / m)``: the geometric-mean endpoint likelihood of the ``m`` scored points.
    ``accepted`` records the share of matches kept at each update.
    """

    def __init__(self, monitor: DegradationMonitor) -> None:
        self.monitor = monitor
        self.accepted: list[float] = []

    def __call__(self, modes: np.ndarray, fitness, rng: np.random.Generator) -> np.ndarray:
        monitor = self.monitor
        if monitor.starts is None or monitor.degrees.shape[0] != modes.shape[0]:
            return modes
        count = max(monitor.n_score_points, 1)
        s_match = np.exp(np.asarray(fitness(modes), dtype=np.float64) / count)
        s_odometry = np.exp(np.asarray(fitness(monitor.starts), dtype=np.float64) / count)
        keep = phi(monitor.degrees) * s_match > s_odometry
        self.accepted.append(float(np.mean(keep)))
        return np.where(keep[:, None], modes, monitor.starts)


class PhiWeighting:
    """Score hook (tempered compensation): every candidate's scan term times ``phi(c)``."""

    def __init__(self, monitor: DegradationMonitor) -> None:
        self.monitor = monitor

    def __call__(self, log_likelihood: np.ndarray, context) -> np.ndarray:
        degrees = self.monitor.degrees
        if degrees.shape[0] != log_likelihood.shape[0]:
            return log_likelihood
        return log_likelihood * phi(degrees)[:, None]


class DegradationPrior:
    """Prior-scale hook (``prior`` compensation): how much the next match trusts odometry.

    Returns ``prior_scale * clip((1 - phi(c)) / (1 - phi(1)), 0, 1)`` for the cloud's mean
    degree ``c`` of the previous update: 0 while ``phi(c) >= 1`` (``c <= 0.5``, not degraded),
    ``prior_scale`` at ``c = 1``. The proposal passes it to the matcher with the motion model's
    covariance (:func:`slamcore.engine.matcher.motion_prior_sigma`), so in a corridor the
    match cannot slide along the axis that the scan leaves free, while in a room the scan keeps
    full authority.
    """

    def __init__(self, monitor: DegradationMonitor, prior_scale: float) -> None:
        self.monitor = monitor
        self.prior_scale = float(prior_scale)
        self.scales: list[float] = []

    def __call__(self) -> float:
        history = self.monitor.history
        degree = history[-1] if history else 0.0
        share = (1.0 - float(phi(degree))) / (1.0 - float(phi(1.0)))
        scale = self.prior_scale * min(max(share, 0.0), 1.0)
        self.scales.append(scale)
        return scale


class RefinerChain:
    """Refine hook that runs ``refiners`` one after the other (APSO, then a compensation)."""

    def __init__(self, refiners: list[Refiner]) -> None:
        self.refiners = refiners

    def __call__(self, modes, fitness, rng):
        for refiner in self.refiners:
            modes = refiner(modes, fitness, rng)
        return modes


@dataclass(frozen=True)
class VariantHooks:
    """The engine hooks of a :class:`VariantsConfig` (None = the baseline's plain step).

    ``refine`` and ``score_weighting`` go to the proposal (:mod:`slamcore.engine.proposal`),
    ``prior_scale`` too (the motion prior's scale of the next match), ``resample_refine`` to the
    engine (run on the poses right after a resampling).
    """

    refine: Refiner | None = None
    score_weighting: ScoreWeighting | None = None
    prior_scale: DegradationPrior | None = None
    resample_refine: Refiner | None = None


def build_hooks(
    variants: VariantsConfig, monitor: DegradationMonitor | None = None
) -> VariantHooks:
    """The hooks of ``variants``.

    ``monitor`` must be the proposal's match observer when a degradation detector is on.
    """
    refiners: list[Refiner] = []
    if variants.apso.enabled:
        refiners.append(ApsoRefiner(variants.apso))
    score_weighting = None
    prior_scale = None
    if variants.degradation != "off":
        if monitor is None:
            raise ValueError("degradation: a DegradationMonitor observing the matches is needed")
        if variants.compensation == "prior":
            prior_scale = DegradationPrior(monitor, variants.prior_scale)
        elif variants.compensation == "faithful":
            refiners.append(OdometryAcceptance(monitor))
        elif variants.compensation == "tempered":
            score_weighting = PhiWeighting(monitor)
        else:
            refiners.append(OdometryPreference(monitor))
    refine = None if not refiners else refiners[0] if len(refiners) == 1 else RefinerChain(refiners)
    resample_refine = ApsoRefiner(variants.apso) if variants.apso.at_resampling else None
    return VariantHooks(refine, score_weighting, prior_scale, resample_refine)
