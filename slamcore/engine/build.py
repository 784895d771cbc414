"""The one place that assembles engines from their configuration.

Callers outside the engine (server, CLI, benchmarks, tests) make engines only here:

- :func:`build_engine` makes a mapping engine (:class:`slamcore.engine.SlamEngine`);
- :func:`load_engine` rebuilds one from a checkpoint;
- :func:`build_localizer` / :func:`load_localizer` do the same for localization on a map.

This module is the only reader of :class:`EngineConfig`: it makes the maps, the scan matcher,
the motion model, the proposal with the variants' hooks, the resampler, the tracker and the
sensor intake, and hands them to :class:`SlamEngine` as constructor arguments. The localizer
gets its sensor intake (front-end section of :class:`LocalizationConfig`) from here too.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from slamcore.degradation.monitor import make_monitor
from slamcore.engine.checkpoint import load_state
from slamcore.engine.config import EngineConfig, LocalizationConfig
from slamcore.engine.intake import RangeLimits, SensorIntake
from slamcore.engine.localization import LOCALIZER_CHECKPOINT, MonteCarloLocalizer
from slamcore.engine.loop_closing import LoopClosing
from slamcore.engine.matcher import ScanMatcher
from slamcore.engine.motion import OdometryMotionModel
from slamcore.engine.proposal import ImprovedProposal, MatchObserver, sample_grid
from slamcore.engine.resampling import Resampler, SystematicResampler
from slamcore.engine.slam import ENGINE_CHECKPOINT, SlamEngine, UpdateRule
from slamcore.engine.tilemap import TiledMapSet
from slamcore.engine.tracking import PoseTracker
from slamcore.engine.truncated_resampling import TruncatedResampler
from slamcore.engine.variants import build_hooks
from slamcore.fusion import FusionConfig, make_frontend
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserSpec, Pose2D

__all__ = [
    "build_engine",
    "load_engine",
    "build_localizer",
    "load_localizer",
    "make_intake",
    "make_maps",
    "make_matcher",
    "make_proposal",
    "make_resampler",
    "make_tracker",
]


def build_engine(
    config: EngineConfig | None = None,
    laser: LaserSpec | None = None,
    seed: int = 0,
    *,
    record_matches: bool = False,
    match_observers: Sequence[MatchObserver] = (),
) -> SlamEngine:
    """A mapping engine for ``config`` (defaults: GMapping's), with its variants' hooks.

    ``laser`` None takes the geometry of the first scan; ``seed`` seeds the engine's only
    random generator (same input and seed give the same output). ``record_matches`` gives the
    engine a :class:`DegradationMonitor` even without a degradation detector, so that
    ``engine.degradation_monitor`` holds every filter update's match (benchmarks read it);
    ``match_observers`` are told of every match after it (training data is recorded so).
    """
    config = config or EngineConfig()
    variants = config.variants
    monitor = None
    if variants.degradation != "off" or record_matches:
        monitor = make_monitor(variants.degradation, variants.mlp_weights)
    hooks = build_hooks(variants, monitor)
    matcher = make_matcher(config)
    proposal = make_proposal(
        config,
        matcher,
        refine=hooks.refine,
        score_weighting=hooks.score_weighting,
        prior_scale=hooks.prior_scale,
        match_observers=([] if monitor is None else [monitor]) + list(match_observers),
    )
    f = config.filter
    return SlamEngine(
        make_maps(config),
        proposal,
        make_resampler(f.resampling),
        make_intake(config.fusion, laser, _range_limits(config), online_mount=True),
        make_tracker(config, matcher),
        rule=UpdateRule(
            f.linear_update,
            f.angular_update,
            f.temporal_update,
            f.huge_jump_translation,
            f.huge_jump_rotation,
        ),
        min_valid_beams=config.laser.min_valid_beams,
        resample_threshold=f.resample_threshold,
        record_means=f.trajectory == "mean",
        resample_refine=hooks.resample_refine,
        degradation_monitor=monitor,
        loop_closing=make_loop_closing(config),
        seed=seed,
        config=config,
    )


def load_engine(path: str | Path) -> SlamEngine:
    """A mapping engine rebuilt from :meth:`SlamEngine.save_checkpoint`, bit for bit.

    Hooks are code, not state: they are rebuilt from the saved configuration.
    """
    state = load_state(path, ENGINE_CHECKPOINT)
    config = EngineConfig.model_validate(state["config"])
    laser = None if state["laser"] is None else LaserSpec.from_dict(state["laser"])
    engine = build_engine(config, laser, int(state["seed"]))
    engine.load_state_dict(state)
    return engine


def build_localizer(
    grid: OccupancyGrid,
    config: LocalizationConfig | None = None,
    laser: LaserSpec | None = None,
    seed: int = 0,
    initial_pose: Pose2D | None = None,
    initial_covariance=None,
) -> MonteCarloLocalizer:
    """A Monte Carlo localizer on ``grid``; no ``initial_pose`` starts global localization."""
    config = config or LocalizationConfig()
    return MonteCarloLocalizer(
        grid,
        config,
        make_intake(config.fusion, laser, RangeLimits(), online_mount=False),
        seed=seed,
        initial_pose=initial_pose,
        initial_covariance=initial_covariance,
    )


def load_localizer(path: str | Path) -> MonteCarloLocalizer:
    """A localizer rebuilt from its checkpoint (map, particles, counters; not the front-end)."""
    state = load_state(path, LOCALIZER_CHECKPOINT)
    geometry = state["grid"]
    grid = OccupancyGrid(
        geometry["resolution"],
        origin=tuple(geometry["origin"]),
        origin_yaw=geometry["origin_yaw"],
        grow=False,
    )
    grid.log_odds = np.ascontiguousarray(state["grid_log_odds"], dtype=np.float32)
    laser = None if state["laser"] is None else LaserSpec.from_dict(state["laser"])
    config = LocalizationConfig.model_validate(state["config"])
    # Any initial pose will do: the particles and the generator are overwritten next.
    localizer = build_localizer(grid, config, laser, state["seed"], initial_pose=Pose2D())
    localizer.load_state_dict(state)
    return localizer


# ---------------------------------------------------------------------------- the parts
def make_maps(config: EngineConfig) -> TiledMapSet:
    """Every particle's map (``map`` section, ``filter.particles``)."""
    m = config.map
    return TiledMapSet(
        config.filter.particles, m.resolution, m.tile_size, m.l_occ, m.l_free, m.l_min, m.l_max
    )


def make_matcher(config: EngineConfig) -> ScanMatcher:
    """The scan matcher of the ``matcher`` section (``laser.min_valid_beams`` too)."""
    m = config.matcher
    return ScanMatcher(
        method=m.method,
        levels=m.levels,
        max_iterations=m.max_iterations,
        max_match_points=m.max_match_points,
        max_score_points=m.max_score_points,
        sampling=m.sampling,
        degenerate_ratio=m.degenerate_ratio,
        likelihood_model=m.likelihood_model,
        likelihood_level=m.likelihood_level,
        sigma=m.sigma,
        kernel_size=m.kernel_size,
        occupied_log_odds=m.occupied_log_odds,
        min_valid_beams=config.laser.min_valid_beams,
        min_score=m.min_score,
        max_correction=(m.max_correction_translation, m.max_correction_rotation),
        lstep=m.lstep,
        astep=m.astep,
        iterations=m.iterations,
    )


def make_proposal(
    config: EngineConfig,
    matcher: ScanMatcher,
    *,
    refine=None,
    score_weighting=None,
    prior_scale=None,
    match_observers: Sequence[MatchObserver] = (),
) -> ImprovedProposal:
    """The improved proposal (``proposal``, ``motion`` sections) around ``matcher``."""
    p = config.proposal
    return ImprovedProposal(
        OdometryMotionModel.from_config(config.motion),
        matcher,
        sample_grid(p.samples_per_axis, p.xy_step, p.theta_step),
        np.array([p.min_sigma_xy, p.min_sigma_xy, p.min_sigma_theta]),
        likelihood_gain=config.filter.likelihood_gain,
        min_score=config.matcher.min_score,
        min_points=config.laser.min_valid_beams,
        refine=refine,
        score_weighting=score_weighting,
        prior_scale=prior_scale,
        match_observers=match_observers,
        motion_prior_scale=config.matcher.motion_prior,
        motion_prior_gate=config.matcher.motion_prior_gate,
    )


def make_loop_closing(config: EngineConfig) -> LoopClosing | None:
    """Loop closure on a pose graph (``loop_closure`` section); None when it is off."""
    section = config.loop_closure
    if not section.enabled:
        return None
    return LoopClosing.create(
        section,
        background=section.background,
        min_correction=section.min_correction,
        min_correction_angle=section.min_correction_angle,
    )


def make_resampler(name: str) -> Resampler:
    """The strategy that ``filter.resampling`` names; ValueError names the known ones."""
    if name == "systematic":
        return SystematicResampler()
    if name == "truncated":
        return TruncatedResampler("corrected")
    if name == "truncated_faithful":
        return TruncatedResampler("faithful")
    raise ValueError(
        f"filter.resampling: unknown strategy {name!r} "
        "(known: systematic, truncated, truncated_faithful)"
    )


def make_tracker(config: EngineConfig, matcher: ScanMatcher) -> PoseTracker | None:
    """Pose tracking between updates (``tracking`` section); None when it is off."""
    if not config.tracking.enabled:
        return None
    return PoseTracker(
        matcher,
        config.tracking.max_points,
        config.laser.min_valid_beams,
        config.matcher.min_score,
    )


def make_intake(
    fusion: FusionConfig,
    laser: LaserSpec | None,
    limits: RangeLimits,
    online_mount: bool,
) -> SensorIntake:
    """Sensor intake with the front-end of ``fusion``; ``online_mount`` lets the laser mount
    follow the front-end's online estimate when ``fusion.extrinsics.online_estimation``."""
    return SensorIntake(
        make_frontend(fusion, laser),
        laser,
        fusion.time.out_of_order_window_s,
        limits,
        online_mount=online_mount and fusion.extrinsics.online_estimation,
    )


def _range_limits(config: EngineConfig) -> RangeLimits:
    laser = config.laser
    return RangeLimits(
        laser.max_range, laser.max_usable_range, laser.max_clear_range, laser.max_free_range
    )
