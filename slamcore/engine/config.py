"""Configuration of the SLAM engine: one pydantic model, one section per part of the filter.

Every field states its unit and its limits. The defaults are GMapping's (``slam_gmapping``), with
the two update thresholds of issue 3 (``linear_update`` 0.5 m, ``angular_update`` 0.25 rad).
Load a file with :meth:`EngineConfig.from_yaml`, override with :meth:`EngineConfig.model_validate`
on a dict, and print the defaults with ``slam config --defaults``.

This module holds every section and imports no engine code: :mod:`slamcore.engine.build` reads
it and hands each part plain values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from slamcore.fusion.config import FusionConfig
from slamcore.graph.config import LoopClosureConfig

__all__ = [
    "FilterConfig",
    "MotionConfig",
    "LaserConfig",
    "MatcherConfig",
    "ProposalConfig",
    "MapConfig",
    "TrackingConfig",
    "ApsoOptions",
    "VariantsConfig",
    "EngineConfig",
    "LocalizationConfig",
    "LocalizationSessionConfig",
    "defaults_yaml",
]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, populate_by_name=True)


class FilterConfig(_Section):
    """The particle filter: size, when a scan is processed, when to resample."""

    particles: int = Field(30, ge=1, le=10000, description="number of particles")
    linear_update: float = Field(
        0.5, ge=0, description="process a scan after the robot travelled this far, m"
    )
    angular_update: float = Field(
        0.25, ge=0, description="... or turned this much, rad (GMapping's ROS default is 0.5)"
    )
    temporal_update: float = Field(
        -1.0, description="... or after this long without an update, s (<= 0 = off)"
    )
    resample_threshold: float = Field(
        0.3,
        gt=0,
        le=1,
        description=(
            "resample when N_eff < threshold * N (Grisetti 2007, eq. 14); 0.3, not GMapping's "
            "0.5, because weights here are tempered by likelihood_gain only (GMapping divides "
            "by ogain * N): 0.5 resampled often enough to lose loop closures (docs/benchmarks.md)"
        ),
    )
    resampling: Literal["systematic", "truncated", "truncated_faithful"] = Field(
        "systematic",
        description=(
            "resampling strategy: systematic (GMapping, low variance), truncated (H-truncation, "
            "corrected) or truncated_faithful (multi-sensor fusion RBPF paper, 3.2, as published)"
        ),
    )
    likelihood_gain: float = Field(
        3.0,
        gt=0,
        description=(
            "GMapping's ogain: particle weights use log-likelihood / likelihood_gain, which "
            "smooths the weights (1 = plain Bayes)"
        ),
    )
    trajectory: Literal["mean", "sample"] = Field(
        "mean",
        description=(
            "what the trajectory holds at filter updates: the proposal mean of each step "
            "(mean) or the drawn particle pose (sample)"
        ),
    )
    huge_jump_translation: float = Field(
        5.0, gt=0, description="an odometry step longer than this is a jump: not trusted, m"
    )
    huge_jump_rotation: float = Field(
        2.0, gt=0, description="an odometry step turning more than this is a jump: not trusted, rad"
    )


class MotionConfig(_Section):
    """Odometry motion model (Probabilistic Robotics 5.4) with GMapping's four noise gains.

    Standard deviations grow linearly with the motion, as in GMapping's ``drawFromMotion``.
    The names follow the ROS gmapping documentation (``s<error><source>``, r = translation,
    t = rotation); the defaults reproduce what GMapping's code draws with its defaults.
    """

    srr: float = Field(0.1, ge=0, description="translation sigma per metre of translation, m/m")
    srt: float = Field(0.1, ge=0, description="translation sigma per radian of rotation, m/rad")
    str_: float = Field(
        0.2, ge=0, alias="str", description="rotation sigma per metre of translation, rad/m"
    )
    stt: float = Field(0.2, ge=0, description="rotation sigma per radian of rotation, rad/rad")
    min_sigma_translation: float = Field(
        0.002, gt=0, description="floor of the translation sigma (zero motion), m"
    )
    min_sigma_rotation: float = Field(
        0.001, gt=0, description="floor of the rotation sigma (zero motion), rad"
    )


class LaserConfig(_Section):
    """Which laser returns the engine uses."""

    max_range: float | None = Field(
        None, gt=0, description="beams at or beyond this are 'no return', m (None = laser's)"
    )
    max_usable_range: float = Field(
        80.0, gt=0, description="beams longer than this are not used for matching, m (maxUrange)"
    )
    max_clear_range: float = Field(
        0.0,
        ge=0,
        description="clear free space along no-return beams up to this, m (0 = off, GMapping)",
    )
    max_free_range: float | None = Field(
        20.0,
        gt=0,
        description=(
            "free space is written only this far from the laser, m; a longer beam still marks "
            "its end point, so sparse long beams do not fill the map with tiles (None = all)"
        ),
    )
    min_valid_beams: int = Field(
        10, ge=1, description="a scan with fewer usable beams is not matched or integrated"
    )


class MatcherConfig(_Section):
    """Scan matcher (:class:`slamcore.engine.matcher.ScanMatcher`), GMapping's names in brackets.

    The default is a coarse-to-fine Gauss-Newton match on the occupancy surface (Hector SLAM);
    ``hill_climb`` is GMapping's search. Both score with the endpoint likelihood field.
    """

    method: Literal["gauss_newton", "hill_climb", "correlative"] = Field(
        "gauss_newton",
        description="matcher: gauss_newton (Hector), hill_climb (GMapping), correlative (Olson)",
    )
    levels: int = Field(
        4, ge=1, le=4, description="Gauss-Newton pyramid levels (blocks 8..1 cells)"
    )
    max_iterations: int = Field(8, ge=1, description="Gauss-Newton iterations per level")
    max_match_points: int = Field(
        120, ge=0, description="end points used to optimize, evenly subsampled (0 = all)"
    )
    max_score_points: int = Field(
        90, ge=0, description="end points used for score and likelihood (0 = all) [lskip]"
    )
    sampling: Literal["even", "normal_space"] = Field(
        "even",
        description=(
            "how those end points are picked: even (over the scan) or normal_space (as many per "
            "surface-normal direction: keeps a corridor's few end-wall and recess points)"
        ),
    )
    degenerate_ratio: float = Field(
        0.0,
        ge=0,
        lt=1,
        description=(
            "the coarse Gauss-Newton levels take no step along a translation direction the "
            "scan does not constrain (finest-level Hessian eigenvalue ratio at most this; a "
            "corridor's axis keeps the odometry; Zhang, Kaess and Singh 2016); 0 = off"
        ),
    )
    likelihood_model: Literal["surface", "field"] = Field(
        "surface", description="scan likelihood: surface (occupancy surface) or field (distance)"
    )
    likelihood_level: int = Field(
        0, ge=0, le=3, description="pyramid level of the surface likelihood (blocks of 2^level)"
    )
    sigma: float = Field(0.05, gt=0, description="endpoint likelihood sigma, m [sigma, lsigma]")
    kernel_size: int = Field(
        1, ge=0, le=5, description="nearest-occupied search half window, cells [kernelSize]"
    )
    occupied_log_odds: float = Field(0.0, description="a cell is occupied above this log-odds")
    min_score: float = Field(
        0.05,
        ge=0,
        le=1,
        description="mean endpoint likelihood below which a match fails [minimumScore]",
    )
    max_correction_translation: float = Field(
        1.0, gt=0, description="a match moving farther than this from its start fails, m"
    )
    max_correction_rotation: float = Field(
        0.5, gt=0, description="a match turning more than this from its start fails, rad"
    )
    motion_prior: float = Field(
        0.0,
        ge=0,
        description=(
            "match with the odometry motion model as a prior along the scan's weak axis, times "
            "this (keeps a corridor's axis at the odometry); 0 = a weak fixed prior only"
        ),
    )
    motion_prior_gate: float = Field(
        1.0,
        gt=0,
        le=1,
        description=(
            "1 = the motion prior in every direction (the measured odom_prior); < 1 = along the "
            "scan's weak axis only, when its lambda_min / lambda_max is below this (a pilot: "
            "worse, docs/benchmarks.md issue 5)"
        ),
    )
    lstep: float = Field(0.05, gt=0, description="hill climb: first translation step, m [lstep]")
    astep: float = Field(0.05, gt=0, description="hill climb: first rotation step, rad [astep]")
    iterations: int = Field(6, ge=1, description="hill climb: step halvings [iterations]")


class ProposalConfig(_Section):
    """Improved proposal (Grisetti 2007, eqs. 9-12): K samples around the scan-match mode."""

    samples_per_axis: int = Field(
        3, ge=1, le=9, description="odd grid size per axis; K = samples_per_axis**3"
    )
    xy_step: float = Field(0.01, gt=0, description="grid spacing in x and y (llsamplestep), m")
    theta_step: float = Field(0.005, gt=0, description="grid spacing in heading, rad")
    min_sigma_xy: float = Field(
        0.003, gt=0, description="floor of the fitted proposal sigma in x and y, m"
    )
    min_sigma_theta: float = Field(
        0.0015, gt=0, description="floor of the fitted proposal sigma in heading, rad"
    )


class MapConfig(_Section):
    """Per-particle occupancy maps (log-odds, copy-on-write tiles)."""

    resolution: float = Field(0.05, gt=0, description="cell edge (GMapping delta), m")
    tile_size: int = Field(
        32,
        ge=8,
        le=1024,
        description=(
            "cells per tile side: the unit of copy-on-write sharing between particles (32: "
            "a third less map memory than 64, same speed, same maps; docs/benchmarks.md)"
        ),
    )
    l_occ: float = Field(2.1972246, gt=0, description="log-odds added to a hit cell (log(0.9/0.1))")
    l_free: float = Field(
        -0.8472979, lt=0, description="log-odds added to a traversed cell (log(0.3/0.7))"
    )
    l_min: float = Field(-5.0, lt=0, description="log-odds clamp, lower bound")
    l_max: float = Field(5.0, gt=0, description="log-odds clamp, upper bound")


class TrackingConfig(_Section):
    """Pose tracking between filter updates against the best particle's map."""

    enabled: bool = Field(True, description="scan-match every scan (False = odometry only)")
    max_points: int = Field(
        90, ge=3, description="beams used for tracking, evenly subsampled (speed), count"
    )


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
    initial_spread_xy: float = Field(
        0.02, ge=0, description="sigma of the random initial velocity in x and y, m"
    )
    initial_spread_theta: float = Field(
        0.01, ge=0, description="sigma of the random initial velocity in heading, rad"
    )
    min_gain: float = Field(
        0.0, ge=0, description="log-likelihood gain a move needs to become a personal best"
    )


class VariantsConfig(_Section):
    """Which of the seed papers' methods the filter uses (all off = GMapping baseline).

    The resampling strategy is ``filter.resampling``; see :mod:`slamcore.engine.variants`.
    """

    apso: ApsoOptions = Field(default_factory=ApsoOptions)
    degradation: Literal["off", "mlp", "mlp_faithful", "hessian"] = Field(
        "off", description="degradation detector (off = no compensation)"
    )
    compensation: Literal["faithful", "tempered", "corrected", "prior"] = Field(
        "corrected", description="how the degradation degree acts (see slamcore.engine.variants)"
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
        """No swarm and no degradation detector: GMapping's filter."""
        return not self.apso.enabled and not self.apso.at_resampling and self.degradation == "off"


SLIP_CHECK_POINTS = 150
"""ICP source points of the localizer's slip check (the mapping default: 500). The map, not the
scan-to-scan ICP, holds the localizer's pose, and the check only flags and bridges wheel slip;
with fewer points it costs less (docs/benchmarks.md, issue 14, per-scan time)."""
SLIP_CHECK_TARGET_POINTS = 400
"""... and its target points (the scan kept for the next check; the mapping default: all)."""
SLIP_CHECK_ICP = {"source_points": SLIP_CHECK_POINTS, "target_points": SLIP_CHECK_TARGET_POINTS}


class LocalizationConfig(BaseModel):
    """Monte Carlo localization on a fixed map; AMCL's parameter names in brackets."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    particles: int = Field(
        500, ge=1, le=100_000, description="particles when an initial pose is given"
    )
    global_particles: int = Field(
        5000,
        ge=1,
        le=100_000,
        description="particles for global localization (no initial pose), spread over free cells",
    )
    global_candidates: int = Field(
        300_000,
        ge=0,
        le=1_000_000,
        description=(
            "global localization draws this many uniform poses, weighs them all by the first "
            "scan and resamples to at most max_particles (0 = global_particles only)"
        ),
    )
    update_min_d: float = Field(
        0.2, ge=0, description="filter update after this much translation, m [update_min_d]"
    )
    update_min_a: float = Field(
        0.2, ge=0, description="... or this much rotation, rad [update_min_a]"
    )
    resample_threshold: float = Field(
        0.5, gt=0, le=1, description="resample when N_eff < threshold * N"
    )
    resample_interval: int = Field(
        2,
        ge=1,
        le=1000,
        description="... and at the latest every this many filter updates [resample_interval]",
    )
    min_particles: int = Field(
        100, ge=1, le=100_000, description="KLD-sampling: fewest particles [min_particles]"
    )
    max_particles: int = Field(
        5000, ge=1, le=100_000, description="KLD-sampling: most particles [max_particles]"
    )
    kld_err: float = Field(
        0.01,
        gt=0,
        lt=1,
        description="KLD-sampling: largest K-L divergence of the sample from the belief [kld_err]",
    )
    kld_z: float = Field(
        0.99,
        gt=0,
        le=10,
        description=(
            "KLD-sampling: the normal quantile z_(1-delta) of Fox 2003, eq. 9; AMCL's default "
            "0.99 taken as z, as AMCL does [kld_z]"
        ),
    )
    kld_bin_xy: float = Field(
        0.5, gt=0, description="KLD-sampling: histogram bin side in x and y, m (AMCL's kd-tree)"
    )
    kld_bin_theta: float = Field(
        0.1745, gt=0, description="KLD-sampling: histogram bin in heading, rad (10 degrees)"
    )
    recovery_alpha_slow: float = Field(
        0.001,
        ge=0,
        le=1,
        description=(
            "augmented MCL: rate of the long-term average likelihood; 0 with "
            "recovery_alpha_fast 0 turns recovery off [recovery_alpha_slow]"
        ),
    )
    recovery_alpha_fast: float = Field(
        0.1,
        ge=0,
        le=1,
        description="augmented MCL: rate of the short-term average [recovery_alpha_fast]",
    )
    recovery_max_fraction: float = Field(
        0.5,
        ge=0,
        le=1,
        description="augmented MCL: at most this fraction of a resampled set is random poses",
    )
    recovery_max_ratio: float = Field(
        0.5,
        gt=0,
        le=1,
        description=(
            "augmented MCL: inject only while the short-term average is below this fraction of "
            "the long-term one (1 = always, as in Probabilistic Robotics; clutter lowers the "
            "agreement a little, a kidnapping a lot)"
        ),
    )
    relocalize_after: int = Field(
        8,
        ge=0,
        description=(
            "kidnap detection: restart global localization after this many filter updates in a "
            "row with the localization score below lost_score (0 = never)"
        ),
    )
    relocalize_through_wall_after: int = Field(
        4,
        ge=0,
        description=(
            "kidnap detection: ... or after this many in a row with more than lost_through_wall "
            "of the beams through mapped walls (0 = never)"
        ),
    )
    relocalize_keep: float = Field(
        1.0,
        ge=0,
        le=1,
        description=(
            "kidnap detection: when the filter relocalizes, this times global_particles poses "
            "drawn from its particles and spread by the initial_sigma_* join the global "
            "candidates, so that a filter only a little off finds the truth near its own cloud"
        ),
    )
    relocalize_local_first: bool = Field(
        True,
        description=(
            "kidnap detection: before a global restart, weigh relocalize_keep x "
            "global_particles poses about the cloud (initial_sigma_*); when the best of them "
            "has fewer than relocalize_local_through_wall of the beams through mapped walls, "
            "the filter starts again about it (a drift in clutter, not a kidnapping)"
        ),
    )
    relocalize_local_gradual: float = Field(
        0.1,
        ge=0,
        le=1,
        description=(
            "kidnap detection: a through-wall streak tries the local fix only when one of the "
            "3 updates before it had more than this fraction of the beams through walls (a "
            "drift creeps up, a kidnapping is sudden)"
        ),
    )
    relocalize_local_through_wall: float = Field(
        0.15,
        ge=0,
        le=1,
        description="kidnap detection: the local fix's largest fraction of beams through walls",
    )
    lost_through_wall: float = Field(
        0.5,
        ge=0,
        le=1,
        description=(
            "kidnap detection: an update whose predicted pose has more than this fraction of "
            "the beams crossing a mapped wall counts towards relocalize_through_wall_after "
            "(unmapped objects only shorten beams)"
        ),
    )
    lost_score: float = Field(
        0.3, ge=0, le=1, description="kidnap detection: a score below this counts as lost"
    )
    short_reading_margin: float = Field(
        0.3,
        ge=0,
        description=(
            "leave out beams that end short of the map's wall by more than this, seen from the "
            "predicted pose (unmapped objects: the beam model's short readings), m; 0 = off"
        ),
    )
    min_mapped_fraction: float = Field(
        0.25,
        ge=0,
        le=1,
        description=(
            "when fewer than this fraction of an update's beams are left after the short "
            "readings (unmapped objects hide the map), the update only predicts: the odometry "
            "carries the belief, no weighing, resampling or distance fit"
        ),
    )
    refine_iterations: int = Field(
        5,
        ge=0,
        le=50,
        description=(
            "Gauss-Newton steps that fit the scan to the map's distance field from the "
            "particles' pose (the reported pose only; 0 = off)"
        ),
    )
    refine_beams: int = Field(
        180, ge=1, le=4096, description="usable beams of that fit, evenly subsampled"
    )
    refine_truncation: float = Field(
        0.1, gt=0, description="the fit uses end points this close to a wall, m"
    )
    refine_max_shift: float = Field(
        0.3, gt=0, description="a fit that moves the pose farther than this is refused, m"
    )
    do_beamskip: bool = Field(
        True,
        description=(
            "skip beams that most particles cannot explain (unmapped beds, people) [do_beamskip]"
        ),
    )
    beam_skip_distance: float = Field(
        0.5,
        gt=0,
        description="a beam ending this near a wall agrees with the map, m [beam_skip_distance]",
    )
    beam_skip_threshold: float = Field(
        0.3,
        ge=0,
        le=1,
        description="skip a beam that agrees for fewer than this fraction of particles "
        "[beam_skip_threshold]",
    )
    beam_skip_error_threshold: float = Field(
        0.9,
        ge=0,
        le=1,
        description=(
            "when more than this fraction of beams would be skipped, use all of them (the "
            "filter is lost, not the map) [beam_skip_error_threshold]"
        ),
    )
    score_tolerance: float = Field(
        0.15,
        gt=0,
        description="localization score: a beam ending this close to a wall is a hit, m",
    )
    score_spread_xy: float = Field(
        0.5,
        gt=0,
        description=(
            "localization score: the hit fraction is scaled by exp(-s^2 / 2 score_spread_xy^2) "
            "of the particles' position spread s, m"
        ),
    )
    initialized_spread_xy: float = Field(
        0.3,
        gt=0,
        description="positionInitialized once the particles' position spread is below this, m",
    )
    score_alarm: float = Field(
        0.5, ge=0, le=1, description="alarm when the localization score stays below this ..."
    )
    score_alarm_s: float = Field(3.0, ge=0, description="... for this long (s, scan stamps)")
    sigma_hit: float = Field(
        0.2, gt=0, description="likelihood field: sigma of the hit Gaussian, m [sigma_hit]"
    )
    z_hit: float = Field(0.95, gt=0, le=1, description="weight of the hit Gaussian [z_hit]")
    z_rand: float = Field(
        0.05, gt=0, le=1, description="weight of random readings, uniform over range [z_rand]"
    )
    likelihood_gain: float = Field(
        10.0,
        gt=0,
        description=(
            "weights use log-likelihood / likelihood_gain (as GMapping's ogain): beams are not "
            "independent; with 1 or 3 a global cloud collapsed onto a look-alike place in 1 "
            "of 8 simulated office runs, with 10 in none (1 = plain Bayes)"
        ),
    )
    max_beams: int = Field(
        60, ge=1, le=4096, description="usable beams per update, evenly subsampled [max_beams]"
    )
    max_distance: float = Field(
        2.0,
        gt=0,
        description="distance field clamp, m; also an end point off the map [likelihood_max_dist]",
    )
    min_valid_beams: int = Field(
        10, ge=1, description="a scan with fewer usable beams does not update the filter"
    )
    initial_sigma_xy: float = Field(
        0.5, gt=0, description="sigma of the initial pose in x and y, m [initial_cov_xx = s^2]"
    )
    initial_sigma_theta: float = Field(
        0.2618, gt=0, description="sigma of the initial heading, rad [initial_cov_aa = s^2]"
    )
    cluster_radius: float = Field(
        0.5, gt=0, description="the pose is the mean of particles this close to the best one, m"
    )
    cluster_angle: float = Field(0.5, gt=0, description="... and at most this far in heading, rad")
    motion: MotionConfig = Field(default_factory=MotionConfig)
    fusion: FusionConfig = Field(
        default_factory=lambda: FusionConfig(icp=SLIP_CHECK_ICP),
        description=(
            "the front-end; its ICP slip check samples SLIP_CHECK_POINTS source and "
            "SLIP_CHECK_TARGET_POINTS target points here unless fusion.icp says otherwise (the "
            "mapping defaults: 500 and all)"
        ),
    )

    @model_validator(mode="before")
    @classmethod
    def _slip_check_points(cls, data: Any) -> Any:
        """A ``fusion`` given without ``icp.source_points`` or ``icp.target_points`` keeps the
        localization's defaults."""
        if isinstance(data, dict) and isinstance(data.get("fusion"), dict):
            fusion = dict(data["fusion"])
            icp = fusion.get("icp")
            if icp is None or isinstance(icp, dict):
                fusion["icp"] = SLIP_CHECK_ICP | dict(icp or {})
                data = data | {"fusion": fusion}
        return data

    @model_validator(mode="after")
    def _particle_bounds(self) -> LocalizationConfig:
        if self.min_particles > self.max_particles:
            raise ValueError(
                f"min_particles ({self.min_particles}) is above max_particles "
                f"({self.max_particles})"
            )
        return self


class LocalizationSessionConfig(BaseModel):
    """A localization session's whole configuration: ``{"localization": {...}}``."""

    model_config = ConfigDict(extra="forbid")

    localization: LocalizationConfig = Field(default_factory=LocalizationConfig)


class LoopClosingConfig(LoopClosureConfig):
    """Loop closure on a pose graph (:mod:`slamcore.graph`), and how the engine applies it."""

    enabled: bool = Field(False, description="search loop closures and optimize the pose graph")
    background: bool = Field(
        False,
        description=(
            "optimize in a worker thread (live sessions: the filter never waits); off, the "
            "optimization runs in the filter update, so a replay is deterministic"
        ),
    )
    min_correction: float = Field(
        0.02,
        ge=0,
        description="apply an optimization only when it moves the latest pose this far, m",
    )
    min_correction_angle: float = Field(0.005, ge=0, description="... or turns it this much, rad")


class EngineConfig(_Section):
    """The whole engine configuration."""

    filter: FilterConfig = Field(default_factory=FilterConfig)
    motion: MotionConfig = Field(default_factory=MotionConfig)
    laser: LaserConfig = Field(default_factory=LaserConfig)
    matcher: MatcherConfig = Field(default_factory=MatcherConfig)
    proposal: ProposalConfig = Field(default_factory=ProposalConfig)
    map: MapConfig = Field(default_factory=MapConfig)
    tracking: TrackingConfig = Field(default_factory=TrackingConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    variants: VariantsConfig = Field(default_factory=VariantsConfig)
    loop_closure: LoopClosingConfig = Field(default_factory=LoopClosingConfig)

    @model_validator(mode="before")
    @classmethod
    def _legacy_variants_resampling(cls, data: Any) -> Any:
        """Files written before December 2026 chose truncated resampling in
        ``variants.resampling``; it is ``filter.resampling`` now (and wins, as it did)."""
        variants = data.get("variants") if isinstance(data, dict) else None
        if not isinstance(variants, dict) or "resampling" not in variants:
            return data
        data = dict(data)
        variants = dict(variants)
        legacy = variants.pop("resampling")
        data["variants"] = variants
        if legacy != "systematic":
            section = data.get("filter") or {}
            if isinstance(section, BaseModel):
                section = section.model_dump()
            data["filter"] = {**section, "resampling": legacy}
        return data

    @classmethod
    def from_yaml(cls, path: str | Path, overrides: dict[str, Any] | None = None) -> EngineConfig:
        """Load a YAML file (sections as in ``slam config --defaults``), then apply overrides."""
        data = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
        return cls.model_validate(merge(data, overrides or {}))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dictionary (YAML keys, e.g. ``str`` not ``str_``)."""
        return self.model_dump(mode="json", by_alias=True)

    def with_overrides(self, overrides: dict[str, Any]) -> EngineConfig:
        """A copy with nested ``{"section": {"field": value}}`` overrides applied and validated."""
        return EngineConfig.model_validate(merge(self.to_dict(), overrides))


def merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Recursive dict merge: ``overrides`` wins, nested dicts are merged key by key."""
    out = dict(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def defaults_yaml(config: EngineConfig | None = None) -> str:
    """YAML of ``config`` (default: the defaults), every field preceded by its description."""
    config = config or EngineConfig()
    lines = ["# slamcore engine configuration (units: m, rad, s)"]
    _emit(config, lines, indent=0)
    return "\n".join(lines) + "\n"


def _emit(model: BaseModel, lines: list[str], indent: int) -> None:
    pad = "  " * indent
    for name, info in type(model).model_fields.items():
        key = info.alias or name
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            doc = (type(value).__doc__ or "").strip().splitlines()
            if doc:
                lines.append(f"{pad}# {doc[0]}")
            lines.append(f"{pad}{key}:")
            _emit(value, lines, indent + 1)
            continue
        if info.description:
            lines.append(f"{pad}# {info.description}")
        dumped = yaml.safe_dump({key: _plain(value)}, default_flow_style=True, width=1000)
        lines.append(pad + dumped.strip().removeprefix("{").removesuffix("}"))


def _plain(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value
