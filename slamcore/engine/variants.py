"""The seed papers' filter variants as switchable engine options (issue 5).

- resampling: ``systematic`` (GMapping), ``truncated`` (H-truncation, corrected) or
  ``truncated_faithful`` (multi-sensor fusion RBPF paper, section 3.2, as published);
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

:func:`make_engine` builds a :class:`SlamEngine` with the hooks and a :class:`MatchRecorder`
around its matcher (the detectors need the matcher's Hessians and the start poses).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from slamcore.degradation import _kernels as degradation_kernels
from slamcore.degradation.compensation import phi
from slamcore.degradation.mlp import DegradationMLP
from slamcore.engine.apso import ApsoSettings, apso_refine
from slamcore.engine.truncated_resampling import TruncatedResampler
from slamcore.geometry import wrap_angles

__all__ = [
    "ApsoOptions",
    "VariantsConfig",
    "MatchRecorder",
    "DegradationMonitor",
    "DegradationPrior",
    "OdometryAcceptance",
    "OdometryPreference",
    "PhiWeighting",
    "build_hooks",
    "hessian_confidence",
    "make_engine",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class ApsoOptions(_Section):
    """APSO refinement of the scan-match modes (improved Gmapping, eqs. 15-17)."""

    enabled: bool = Field(False, description="run the swarm after every scan match")
    at_resampling: bool = Field(
        False,
        description=(
            "also run it right after every resampling, on the resampled poses, to spread the "
            "copies of one parent (the paper's second use)"
        ),
    )
    iterations: int = Field(5, ge=1, le=50, description="swarm iterations T")
    inertia_max: float = Field(0.9, ge=0, le=2, description="inertia w at t = 0")
    inertia_min: float = Field(0.4, ge=0, le=2, description="inertia w at t = T")
    c1: float = Field(1.5, ge=0, description="cognitive (personal best) gain")
    c2: float = Field(1.5, ge=0, description="social (global best) gain")
    max_step_xy: float = Field(0.05, gt=0, description="velocity clamp in x and y, m")
    max_step_theta: float = Field(0.02, gt=0, description="velocity clamp in heading, rad")
    min_gain: float = Field(
        0.0, ge=0, description="log-likelihood gain a move needs to become a personal best"
    )

    def settings(self) -> ApsoSettings:
        return ApsoSettings(
            iterations=self.iterations,
            inertia_max=self.inertia_max,
            inertia_min=self.inertia_min,
            c1=self.c1,
            c2=self.c2,
            max_step_xy=self.max_step_xy,
            max_step_theta=self.max_step_theta,
            min_gain=self.min_gain,
        )


class VariantsConfig(_Section):
    """Which of the seed papers' methods the filter uses (all off = GMapping baseline)."""

    resampling: Literal["systematic", "truncated", "truncated_faithful"] = Field(
        "systematic", description="resampling strategy"
    )
    apso: ApsoOptions = Field(default_factory=ApsoOptions)
    degradation: Literal["off", "mlp", "mlp_faithful", "hessian"] = Field(
        "off", description="degradation detector (off = no compensation)"
    )
    compensation: Literal["faithful", "tempered", "corrected", "prior"] = Field(
        "corrected", description="how the degradation degree acts (see module notes)"
    )
    prior_scale: float = Field(
        3.0,
        gt=0,
        description=(
            "compensation 'prior': the scan match's odometry motion prior at full degradation, "
            "times the motion model (matcher.motion_prior units)"
        ),
    )
    mlp_weights: str | None = Field(
        None, description="weights file of the MLP (None = the shipped mlp_weights.npz)"
    )

    @property
    def is_baseline(self) -> bool:
        return (
            self.resampling == "systematic"
            and not self.apso.enabled
            and not self.apso.at_resampling
            and self.degradation == "off"
        )


HESSIAN_THRESHOLD = 0.45
"""Default threshold on ``1 - sqrt(lambda_min / lambda_max)`` (the shipped weights file holds
the one calibrated by ``ops/train/train_degradation.py``)."""
HESSIAN_SOFTNESS = 0.05
"""Width of the logistic that turns the Hessian degree into a confidence, dimensionless."""


def hessian_confidence(raw: np.ndarray, threshold: float = HESSIAN_THRESHOLD) -> np.ndarray:
    """Degradation confidence ``c`` in [0, 1] from the raw Hessian degree: 0.5 at ``threshold``.

    The raw degree of a corridor is about 0.6 and of a room about 0.25, which ``phi`` would
    barely tell apart (``phi(0.6) = 0.90``); the MLP's ``c`` is a class probability, so the
    Hessian degree is mapped to one by a logistic around the calibrated threshold.
    """
    raw = np.ascontiguousarray(raw, dtype=np.float64).ravel()
    out = np.empty_like(raw)
    degradation_kernels.logistic_confidence(raw, threshold, HESSIAN_SOFTNESS, out)
    return out


class DegradationMonitor:
    """Degradation degree of the current filter update, from the last scan match.

    ``degrees`` (N,) in [0, 1] per particle (the MLP gives one value for the cloud); ``axes``
    (N, 2) unit vectors of the weakly constrained direction in the world frame. ``latencies``
    collects the detector's inference times (s).
    """

    def __init__(
        self,
        detector: str,
        mlp: DegradationMLP | None = None,
        hessian_threshold: float = HESSIAN_THRESHOLD,
    ) -> None:
        self.detector = detector
        self.mlp = mlp
        self.hessian_threshold = hessian_threshold
        self.starts: np.ndarray | None = None
        self.batch = None
        self.n_score_points = 0
        self.degrees = np.zeros(0)
        self.axes = np.zeros((0, 2))
        self.latencies: list[float] = []
        self.history: list[float] = []

    def observe(self, starts: np.ndarray, batch, n_score_points: int = 0) -> None:
        """Called by :class:`MatchRecorder` after every ``match_all``."""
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
            raw, self.axes = _hessian_degrees(np.asarray(batch.hessians))
            self.degrees = hessian_confidence(raw, self.hessian_threshold)
        self.latencies.append(time.perf_counter() - started)
        self.history.append(float(self.degrees.sum()) / max(n, 1))


class MatchRecorder:
    """Wraps a scan matcher: every ``match_all`` is reported to a :class:`DegradationMonitor`."""

    def __init__(self, matcher, monitor: DegradationMonitor) -> None:
        self._matcher = matcher
        self.monitor = monitor

    def match_all(self, maps, initial_poses, points, particles=None, **prior):
        batch = self._matcher.match_all(maps, initial_poses, points, particles, **prior)
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        n_valid = int(np.count_nonzero(np.all(np.isfinite(points), axis=1)))
        limit = int(getattr(self._matcher, "max_score_points", 0) or 0)
        self.monitor.observe(initial_poses, batch, min(n_valid, limit) if limit else n_valid)
        return batch

    def __getattr__(self, name: str):
        return getattr(self._matcher, name)


def _cloud_major_axis(xy: np.ndarray) -> np.ndarray:
    axis = np.empty(2)
    degradation_kernels.cloud_major_axis(np.ascontiguousarray(xy, dtype=np.float64), axis)
    return axis


def _hessian_degrees(hessians: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-particle degree (N,) and weak axis (N, 2) of the translational Hessian blocks.

    :func:`slamcore.degradation.hessian_degradation` for every particle in one numba call
    (non-finite or non-positive blocks give degree 1).
    """
    hessians = np.ascontiguousarray(hessians, dtype=np.float64).reshape(-1, 3, 3)
    degrees = np.empty(hessians.shape[0])
    axes = np.empty((hessians.shape[0], 2))
    degradation_kernels.hessian_degrees(hessians, degrees, axes)
    return degrees, axes


class ApsoRefiner:
    """Refine hook: :func:`apso_refine` of the modes against each particle's own map."""

    def __init__(self, settings: ApsoSettings) -> None:
        self.settings = settings
        self.gains: list[float] = []

    def __call__(self, modes: np.ndarray, fitness, rng: np.random.Generator) -> np.ndarray:
        result = apso_refine(modes, fitness, rng, self.settings)
        self.gains.append(float(result.best_history[-1] - result.best_history[0]))
        return result.poses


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


class _Chain:
    def __init__(self, refiners: list) -> None:
        self.refiners = refiners

    def __call__(self, modes, fitness, rng):
        for refiner in self.refiners:
            modes = refiner(modes, fitness, rng)
        return modes


def make_detector(variants: VariantsConfig) -> DegradationMonitor:
    """The degradation monitor for ``variants.degradation`` (MLP weights loaded once)."""
    mlp = None
    threshold = HESSIAN_THRESHOLD
    if variants.degradation in ("mlp", "mlp_faithful"):
        mlp = load_mlp(variants.degradation, variants.mlp_weights)
    elif variants.degradation == "hessian":
        from slamcore.degradation.mlp import default_weights_path

        path = variants.mlp_weights or default_weights_path()
        if Path(path).exists():
            with np.load(path) as data:
                if "hessian_threshold" in data:
                    threshold = float(data["hessian_threshold"])
    return DegradationMonitor(variants.degradation, mlp, threshold)


def load_mlp(kind: str, path: str | None = None) -> DegradationMLP:
    """The shipped (or given) MLP of ``kind`` ``"mlp"`` (corrected) or ``"mlp_faithful"``."""
    from slamcore.degradation.mlp import default_weights_path

    source = path or default_weights_path()
    with np.load(source) as data:
        prefix = "faithful_" if kind == "mlp_faithful" else "corrected_"
        if f"{prefix}w0" not in data:
            return DegradationMLP.load(source)
        count = sum(1 for key in data.files if key.startswith(prefix + "w"))
        weights = [data[f"{prefix}w{i}"] for i in range(count)]
        biases = [data[f"{prefix}b{i}"] for i in range(count)]
    normalization = "faithful" if kind == "mlp_faithful" else "corrected"
    return DegradationMLP(weights, biases, normalization)


def build_hooks(variants: VariantsConfig, monitor: DegradationMonitor | None = None) -> dict:
    """Engine hooks (``refine``, ``score_weighting``, ``resampler``, ``prior_scale``,
    ``resample_refine``) of ``variants``.

    ``monitor`` must be reported to by a :class:`MatchRecorder` around the engine's matcher
    when a degradation detector is on (:func:`make_engine` does it).
    """
    resampler = None
    if variants.resampling == "truncated":
        resampler = TruncatedResampler("corrected")
    elif variants.resampling == "truncated_faithful":
        resampler = TruncatedResampler("faithful")
    refiners: list = []
    if variants.apso.enabled:
        refiners.append(ApsoRefiner(variants.apso.settings()))
    score_weighting = None
    prior_scale = None
    if variants.degradation != "off":
        if monitor is None:
            raise ValueError("degradation: a DegradationMonitor is needed (use make_engine)")
        if variants.compensation == "prior":
            prior_scale = DegradationPrior(monitor, variants.prior_scale)
        elif variants.compensation == "faithful":
            refiners.append(OdometryAcceptance(monitor))
        elif variants.compensation == "tempered":
            score_weighting = PhiWeighting(monitor)
        else:
            refiners.append(OdometryPreference(monitor))
    refine = None if not refiners else refiners[0] if len(refiners) == 1 else _Chain(refiners)
    resample_refine = None
    if variants.apso.at_resampling:
        resample_refine = ApsoRefiner(variants.apso.settings())
    return {
        "refine": refine,
        "score_weighting": score_weighting,
        "resampler": resampler,
        "prior_scale": prior_scale,
        "resample_refine": resample_refine,
    }


def install_variants(engine, variants: VariantsConfig) -> None:
    """Fit ``engine`` with the hooks of ``variants`` (its own hooks, if any, are replaced).

    A :class:`MatchRecorder` goes around the engine's matcher so the detectors see every
    ``match_all``; ``engine.degradation_monitor`` and ``engine.variants`` are set.
    """
    monitor = make_detector(variants)
    hooks = build_hooks(variants, monitor)
    if hooks["resampler"] is not None:
        engine.resampler = hooks["resampler"]
    engine.proposal.refine = hooks["refine"]
    engine.proposal.score_weighting = hooks["score_weighting"]
    engine.proposal.prior_scale = hooks["prior_scale"]
    engine.resample_refine = hooks["resample_refine"]
    engine.proposal.matcher = MatchRecorder(engine.proposal.matcher, monitor)
    engine.degradation_monitor = monitor
    engine.variants = variants


def make_engine(engine_config, variants: VariantsConfig | None, laser=None, seed: int = 0):
    """A :class:`SlamEngine` with ``variants`` (default: ``engine_config.variants``)."""
    from slamcore.engine.slam import SlamEngine

    if variants is not None:
        engine_config = engine_config.model_copy(update={"variants": variants})
    engine = SlamEngine(engine_config, laser=laser, seed=seed)
    if engine.degradation_monitor is None:  # the baseline: still record matches for detectors
        install_variants(engine, engine_config.variants)
    return engine
