"""Localization on a saved map: Monte Carlo localization (AMCL) with a likelihood-field model.

Thrun, Burgard and Fox, *Probabilistic Robotics* (2005): the particle filter of section 8.3
(Table 8.2, MCL), the odometry motion model of section 5.4 (:mod:`slamcore.engine.motion`) and
the likelihood-field sensor model of section 6.4 (Table 6.3) over a fixed occupancy grid. As in
ROS ``amcl``, the filter updates only after the robot moved ``update_min_d`` or turned
``update_min_a``, and resamples every ``resample_interval`` updates (or when ``N_eff`` falls
below half the particles) with KLD-sampling (Fox 2003), so the set shrinks to
``min_particles`` while tracking and grows to ``max_particles`` when the belief spreads.
Augmented MCL (Probabilistic Robotics, Table 8.3) injects random poses in free space when the
measurement likelihood drops; a tight cloud whose beams cross mapped walls (``lost_through_wall``)
or whose localization score stays below ``lost_score`` restarts global localization (a
kidnapped robot). AMCL's beam skipping leaves out beams that the map cannot explain (unmapped
beds, trolleys, people). Without an initial pose, ``global_candidates`` poses uniform over the
free cells are weighed by the first scan and resampled to ``max_particles`` (global
localization). The localizer answers the same calls
as :class:`slamcore.engine.SlamEngine`, so the server hosts it like a mapping engine whose map
never changes. Parts: :mod:`slamcore.engine.adaptive_mcl`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from slamcore.engine import _localization_kernels as kernels
from slamcore.engine.adaptive_mcl import (
    FreeSpace,
    KldSampler,
    LikelihoodAverages,
    localization_score,
    spread_xy,
)
from slamcore.engine.checkpoint import save_state
from slamcore.engine.config import LocalizationConfig, LocalizationSessionConfig
from slamcore.engine.intake import IntakeInput, SensorIntake, subsample
from slamcore.engine.motion import OdometryMotionModel, decompose
from slamcore.engine.resampling import n_effective, normalize_log_weights
from slamcore.geometry import between, compose, transform_points, wrap_angles
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserScan, Pose2D, PoseEstimate

__all__ = [
    "LOCALIZER_CHECKPOINT",
    "LocalizationConfig",
    "LocalizationSessionConfig",
    "MonteCarloLocalizer",
    "distance_field",
]

LOCALIZER_CHECKPOINT = "monte_carlo_localizer"

MAP_VERSION = 1
"""The fixed map's version: it never changes, so the stream sends it once."""
TILE_SIZE = 64
"""Cells per tile side reported to the map stream."""
FREE_THRESHOLD = 0.25
"""Cells with an occupancy probability below this are free (global sampling)."""
OCCUPIED_THRESHOLD = 0.65
"""Cells above this are walls in the distance transform (map_server's occupied_thresh)."""
HIDDEN_LOST_FACTOR = 2
"""Updates in a row with the map hidden count as lost after this times relocalize_after."""
LOCAL_FIX_HISTORY = 3
"""A through-wall streak crept up when one of this many updates before it had some."""
LOCAL_FIX_RANKED = 64
"""The local fix ranks this many of its likeliest poses again by their beams through walls."""


class MonteCarloLocalizer(IntakeInput):
    """Localize a robot on a fixed grid; feed odometry, IMU and scans like a :class:`SlamEngine`.

    Build one with :func:`slamcore.engine.build.build_localizer`.

    Parameters
    ----------
    grid : the map (its cells above ``OCCUPIED_THRESHOLD`` are walls).
    config : localization configuration (defaults: AMCL's, see :class:`LocalizationConfig`).
    intake : sensor input: front-end, laser (None in it: the first scan's geometry), timestamp
        checks (:class:`slamcore.engine.intake.SensorIntake`).
    seed : seed of the localizer's only random generator.
    initial_pose : the base pose in the map frame at the first scan, or None for global
        localization.
    initial_covariance : (3, 3) over x, y, theta (m^2, rad^2); default from the config sigmas.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        config: LocalizationConfig,
        intake: SensorIntake,
        seed: int = 0,
        initial_pose: Pose2D | None = None,
        initial_covariance: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.grid = grid
        self.intake = intake
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.motion = OdometryMotionModel.from_config(self.config.motion)
        self.distance = distance_field(grid, self.config.max_distance)
        cfg = self.config
        self.free_space = FreeSpace(grid, _logit(FREE_THRESHOLD))
        self.sampler = KldSampler(cfg.min_particles, cfg.max_particles, cfg.kld_err, cfg.kld_z,
                                  cfg.kld_bin_xy, cfg.kld_bin_theta)  # fmt: skip
        self.averages = LikelihoodAverages(
            cfg.recovery_alpha_slow,
            cfg.recovery_alpha_fast,
            cfg.recovery_max_fraction,
            cfg.recovery_max_ratio,
        )
        self.position_initialized = False
        self.n_relocalizations = 0
        self.n_local_fixes = 0  # drifted filters set right nearby (no global restart)
        self._updates_since_resample = 0
        self._lost_updates = 0  # filter updates in a row with the score below lost_score
        self._through_updates = 0  # ... with the beams through walls above lost_through_wall
        self._low_since: float | None = None  # scan stamp since which the score is low
        self._score = 0.0
        self._through = 0.0  # the last update's fraction of beams through a mapped wall
        self._beams = np.zeros((0, 2))  # the last update's beams (base frame)
        self.step = -1  # filter updates so far; -1 = none yet
        self.n_scans = 0
        self.n_resamples = 0
        self._update_odom: np.ndarray | None = None  # odometry pose at the last update
        self._last_odom: np.ndarray | None = None  # odometry pose at the newest scan
        self._records: list[tuple[float, float, float, float]] = []
        self._scores: list[float] = []  # localization score of each trajectory row
        self._last_scan_world = np.zeros((0, 2))
        if initial_pose is None:
            self.start_global_localization()
        else:
            self.set_initial_pose(initial_pose, initial_covariance)

    # ------------------------------------------------------------------ initialization
    def set_initial_pose(self, pose: Pose2D, covariance: np.ndarray | None = None) -> None:
        """Particles from a Gaussian about ``pose`` (the robot now), like AMCL's /initialpose."""
        cfg = self.config
        if covariance is None:
            sigmas = (cfg.initial_sigma_xy, cfg.initial_sigma_xy, cfg.initial_sigma_theta)
            covariance = np.diag(np.square(sigmas))
        covariance = np.asarray(covariance, dtype=np.float64).reshape(3, 3)
        count = int(np.clip(cfg.particles, cfg.min_particles, cfg.max_particles))
        poses = self.rng.multivariate_normal(pose.as_array(), covariance, count)
        poses[:, 2] = wrap_angles(poses[:, 2])
        self._reset(poses, pose.as_array())
        self.position_initialized = True

    def start_global_localization(self) -> None:
        """Particles uniform over the free cells with uniform headings (AMCL's service)."""
        cfg = self.config
        count = int(np.clip(cfg.global_particles, cfg.min_particles, cfg.max_particles))
        # more candidates than the filter keeps: the first scan's weights pick the few near the
        # truth, which 5,000 uniform poses over 1,000 m^2 and 360 degrees rarely hold
        count = max(count, cfg.global_candidates)
        self._reset(self.free_space.sample(count, self.rng), None)
        self.position_initialized = False

    def _reset(self, poses: np.ndarray, pose: np.ndarray | None) -> None:
        self.poses = np.ascontiguousarray(poses, dtype=np.float64)
        self.log_weights = np.zeros(self.poses.shape[0])
        self._pose_at_update = self._cluster_mean() if pose is None else pose.copy()
        self._pose = self._pose_at_update.copy()
        self._update_odom = self._last_odom  # the pose holds now: motion counts from here
        self._force_update = True
        self._updates_since_resample = 0
        self._lost_updates = self._through_updates = self._hidden_updates = 0
        self._recent_through: list[float] = []  # the last updates' through-wall fractions
        self._gradual = False  # whether the through-wall streak crept up (a drift)
        self.averages.reset()
        self._spread = spread_xy(self.poses, normalize_log_weights(self.log_weights))

    # ------------------------------------------------------------------ sensor input
    def add_scan(self, scan: LaserScan) -> PoseEstimate:
        """Process one scan; every scan gets a pose estimate in the map frame."""
        started = time.perf_counter()
        taken = self.intake.take_scan(scan)
        self.n_scans += 1
        points = taken.points
        diagnostics: dict[str, object] = {"usable_beams": taken.n_usable}
        if taken.odom_pose is None:
            diagnostics["skipped"] = "no_odometry"
            return self._estimate(scan, started, False, diagnostics)
        odom = taken.odom_pose
        self._last_odom = odom
        if self._update_odom is None:
            self._update_odom = odom
        if points.shape[0] < self.config.min_valid_beams:
            diagnostics["skipped"] = "too_few_valid_beams"
        updated = "skipped" not in diagnostics and (self._force_update or self._moved(odom))
        if updated:
            self._filter_update(odom, points, scan.range_max, diagnostics)
        else:
            self._pose = compose(self._pose_at_update, between(self._update_odom, odom))
        self._records.append((scan.timestamp, *(float(v) for v in self._pose)))
        self._last_scan_world = transform_points(self._pose, points)
        if "skipped" not in diagnostics:
            self._score_scan(scan.timestamp, points, updated)
        self._scores.append(0.0 if "skipped" in diagnostics else self._score)
        return self._estimate(scan, started, updated, diagnostics)

    # ------------------------------------------------------------------ the filter
    def _filter_update(self, odom, points, range_max: float, diagnostics: dict) -> None:
        """One MCL step: predict, weigh, average the likelihood, resample (KLD, with random
        poses), then relocalize globally when the score has stayed low."""
        cfg = self.config
        # predict: sample the odometry motion since the last update (PR Table 5.6)
        if not self._force_update:
            u = decompose(self._update_odom, odom)
            self.poses = np.ascontiguousarray(self.motion.sample(self.poses, u, self.rng))
        # weigh: likelihood field of a subsample of the beams (PR Table 6.3) less the short
        # readings at the predicted pose, with beam skipping
        beams = subsample(points, cfg.max_beams)
        predicted = compose(self._pose_at_update, between(self._update_odom, odom))
        agreement = self._hit_fraction(predicted, beams)  # all beams: what rejection hides
        beams, n_short, hidden = self._mapped_beams(predicted, beams)
        if hidden:
            # unmapped objects hide the map: the few beams left let clutter that happens to
            # end on a wall turn the belief, so the odometry alone carries it through
            log_likelihood, skipped = np.zeros(self.poses.shape[0]), 0
            diagnostics["map_hidden"] = True
        else:
            log_likelihood, skipped = self.weigh(self.poses, beams, range_max)
        beam_likelihood = float(np.mean(np.exp(log_likelihood / max(beams.shape[0], 1))))
        # augmented MCL (PR Table 8.3) on the particles' average per-beam likelihood of the
        # kept beams (AMCL's w_avg, the beam count taken out): the short-reading rejection
        # keeps unmapped objects out of it; on the fraction of all beams near a wall instead,
        # a ward full of beds injected random poses that won
        random_fraction = 0.0 if hidden else self.averages.update(beam_likelihood)
        self.log_weights = self.log_weights + log_likelihood / cfg.likelihood_gain
        self.log_weights -= self.log_weights.max()
        self.step += 1
        self._updates_since_resample += 1
        # the belief's spread, before resampling adds random poses that carry no weight yet
        self._spread = spread_xy(self.poses, normalize_log_weights(self.log_weights))
        # resample (KLD-sampling) every resample_interval updates or when N_eff is low
        n_eff = n_effective(normalize_log_weights(self.log_weights))
        # while the belief is still spread (global localization), resample only when N_eff
        # says so: every resampling step loses the minority hypotheses' particles
        resampled = not hidden and (
            self.poses.shape[0] > cfg.max_particles
            or (self.position_initialized and self._updates_since_resample >= cfg.resample_interval)
            or n_eff < cfg.resample_threshold * self.poses.shape[0]
        )
        injected = 0
        if resampled:
            injected = self._resample(random_fraction)
        diagnostics.update(
            resampled=bool(resampled),
            n_effective_before_resampling=n_eff,
            skipped_beams=int(skipped),
            short_beams=int(n_short),
            random_fraction=random_fraction,
            agreement=agreement,
            beam_likelihood=beam_likelihood,
            injected=injected,
        )
        self._update_odom = odom
        self._force_update = False
        mean = self._cluster_mean()
        self._pose_at_update = mean if hidden else self._refine(mean, points, diagnostics)
        self._pose = self._pose_at_update.copy()
        self._beams = beams
        # a short beam never crosses a wall, so where the map is hidden the fraction of all the
        # beams still means something (that of the few kept ones does not)
        seen = subsample(points, cfg.max_beams) if hidden else beams
        self._through = self._through_wall_fraction(self._pose, seen)
        diagnostics["through_wall"] = self._through
        self._watch_lost(beams, points, range_max, hidden, diagnostics)

    def _resample(self, random_fraction: float) -> int:
        """KLD-sized draw by weight, ``random_fraction`` of it replaced by free-space poses."""
        parents = self.sampler.draw(self.poses, normalize_log_weights(self.log_weights), self.rng)
        injected = int(self.rng.binomial(parents.size, random_fraction)) if random_fraction else 0
        kept = self.poses[parents[: parents.size - injected]]
        if injected:
            kept = np.concatenate((kept, self.free_space.sample(injected, self.rng)))
        self.poses = np.ascontiguousarray(kept)
        self.log_weights = np.zeros(self.poses.shape[0])
        self._updates_since_resample = 0
        self.n_resamples += 1
        return injected

    def _watch_lost(self, beams, points, range_max: float, hidden: bool, diagnostics) -> None:
        """Kidnap detection: an initialized filter whose score stays below ``lost_score`` for
        ``relocalize_after`` updates, or whose reported pose has more than ``lost_through_wall``
        of the beams crossing a mapped wall for ``relocalize_through_wall_after`` updates,
        restarts global localization, unless a pose nearby explains the scan (the local fix,
        tried at each such update); updates where unmapped objects hide the map (``hidden``)
        count only after ``HIDDEN_LOST_FACTOR`` x ``relocalize_after`` of them in a row. A
        spreading-out filter becomes initialized once its particles are tight."""
        cfg = self.config
        spread = self._spread
        if not self.position_initialized:
            self.position_initialized = spread <= cfg.initialized_spread_xy
            return
        match = self._hit_fraction(self._pose, beams) * (1.0 - self._through)
        score = localization_score(match, spread, cfg.score_spread_xy)
        # only a tight cloud counts: one still spread about a given initial pose is converging
        tight = spread <= cfg.initialized_spread_xy
        # a wrong pose can make every beam look short: a long hidden stretch counts as lost
        self._hidden_updates = self._hidden_updates + 1 if hidden else 0
        long_hidden = self._hidden_updates > HIDDEN_LOST_FACTOR * cfg.relocalize_after
        lost = (long_hidden or (score < cfg.lost_score and not hidden)) and tight
        # unmapped objects only shorten beams; a look-alike place that keeps most beams on
        # walls (the score stays up) still puts many of them through the map's walls
        through = self._through > cfg.lost_through_wall and tight
        self._lost_updates = self._lost_updates + 1 if lost else 0
        if through and self._through_updates == 0:
            # a kidnapping is sudden (the updates before matched); a drift in clutter creeps
            self._gradual = max(self._recent_through, default=0.0) >= cfg.relocalize_local_gradual
        self._through_updates = self._through_updates + 1 if through else 0
        if not hidden:
            self._recent_through = [*self._recent_through, self._through][-LOCAL_FIX_HISTORY:]
        by_score = bool(cfg.relocalize_after) and self._lost_updates >= cfg.relocalize_after
        by_wall = bool(cfg.relocalize_through_wall_after) and (
            self._through_updates >= cfg.relocalize_through_wall_after
        )
        if not (by_score or by_wall or (through and cfg.relocalize_through_wall_after)):
            return
        # a filter that drifted (clutter hides the walls, the heading creeps) is fixed nearby;
        # a global restart among unmapped objects lands on look-alikes
        local = None
        if cfg.relocalize_local_first and (by_score or self._gradual):
            local = self._local_fix(points, range_max)
        if local is not None:
            diagnostics["local_fix"] = True
            self._reinitialize_near(local)
        elif by_score or by_wall:
            diagnostics["relocalized"] = "score" if by_score else "through_wall"
            self._relocalize()

    def _local_fix(self, points: np.ndarray, range_max: float) -> np.ndarray | None:
        """A pose near the cloud that explains the scan ``points`` (base frame), or None.

        ``relocalize_keep`` x ``global_particles`` poses drawn from the particles by weight and
        spread by the initial pose's sigmas are weighed by ``max_beams`` of all the beams (the
        short-reading rejection at a wrong pose drops the beams that would correct it). The
        likelihood field cannot see a beam pass through a wall, and unmapped objects give a
        pose slid along a corridor more likelihood than the truth, so the best
        ``LOCAL_FIX_RANKED`` are ranked again by their beams through walls; the one with the
        fewest, fitted to the distance field, is the answer when fewer than
        ``relocalize_local_through_wall`` of its kept beams cross a wall. A kidnapped robot's
        scan has no such pose within a metre of the wrong belief."""
        cfg = self.config
        count = max(int(round(cfg.relocalize_keep * cfg.global_particles)), 1)
        candidates = self._spread_cloud(count)
        beams = subsample(points, cfg.max_beams)
        log_likelihood = self.log_likelihood(candidates, beams, range_max)
        ranked = np.argsort(-log_likelihood)[:LOCAL_FIX_RANKED]
        through = self._kept_through_wall(candidates[ranked], beams)
        best = candidates[ranked[int(np.argmin(through))]]  # argmin: the likeliest of ties
        fitted = self._refine(best, points, {})
        # the fit can slide back along a corridor
        through = self._kept_through_wall(np.stack((fitted, best)), beams)
        ok = np.flatnonzero(through < cfg.relocalize_local_through_wall)
        return (fitted, best)[ok[0]] if ok.size else None

    def _kept_through_wall(self, poses: np.ndarray, beams: np.ndarray) -> np.ndarray:
        """Fraction (N,) of ``beams`` not short at each of ``poses`` (N, 3) that cross a wall."""
        mount = self.laser.mount if self.laser is not None else None
        sensor = np.array([0.0, 0.0] if mount is None else [mount.x, mount.y])
        in_grid, beams = self._grid_frame(poses, beams)
        out = np.empty(in_grid.shape[0])
        margin = self.config.short_reading_margin
        kernels.kept_through_wall_fractions(in_grid, sensor, beams, self.distance,
                                            self.grid.resolution, margin, max(margin, 0.1),
                                            out)  # fmt: skip
        return out

    def _reinitialize_near(self, pose: np.ndarray) -> None:
        """Particles about ``pose`` as for a new initial pose, the filter still initialized."""
        cfg = self.config
        sigmas = np.array([cfg.initial_sigma_xy, cfg.initial_sigma_xy, cfg.initial_sigma_theta])
        odom = self._update_odom
        self.set_initial_pose(Pose2D(*pose), np.diag(np.square(0.5 * sigmas)))
        self._update_odom = odom
        self._force_update = False
        self.n_local_fixes += 1

    def _relocalize(self) -> None:
        """Restart global localization, the current belief kept in the candidates.

        ``relocalize_keep`` times ``global_particles`` poses drawn from the particles by weight
        and spread by the initial pose's sigmas join the uniform candidates of
        :meth:`start_global_localization`; the next scan weighs them all alike. A filter that
        was only a little off in a ward full of unmapped objects finds the truth near its own
        cloud, a kidnapped one among the candidates."""
        cfg = self.config
        count = int(round(cfg.relocalize_keep * cfg.global_particles))
        kept = self._spread_cloud(count)
        odom = self._update_odom
        self.start_global_localization()
        if count:
            self.poses = np.ascontiguousarray(np.concatenate((self.poses, kept)))
            self.log_weights = np.zeros(self.poses.shape[0])
        self._update_odom = odom
        self.n_relocalizations += 1

    def _spread_cloud(self, count: int) -> np.ndarray:
        """``count`` poses (count, 3) drawn from the particles by weight and spread by the
        initial pose's sigmas: a filter a little off needs particles near the truth."""
        cfg = self.config
        weights = normalize_log_weights(self.log_weights)
        kept = self.poses[self.rng.choice(self.poses.shape[0], size=count, p=weights)]
        noise = self.rng.normal(size=(count, 3))
        kept = kept + noise * [cfg.initial_sigma_xy, cfg.initial_sigma_xy, cfg.initial_sigma_theta]
        kept[:, 2] = wrap_angles(kept[:, 2])
        return kept

    def _refine(self, pose: np.ndarray, points: np.ndarray, diagnostics: dict) -> np.ndarray:
        """``pose`` fitted to the map by Gauss-Newton on the distance field (an initialized
        filter only); the fit is refused when it moves the pose more than
        ``refine_max_shift`` or uses fewer than ``min_valid_beams`` end points."""
        cfg = self.config
        if cfg.refine_iterations == 0 or not self.position_initialized:
            return pose
        beams = subsample(points, cfg.refine_beams)
        if cfg.short_reading_margin > 0:
            beams, _ = self._drop_short(pose, beams)
        in_grid, beams = self._grid_frame(pose[None, :], beams)
        fitted = np.empty(3)
        used = kernels.refine_pose(in_grid[0], beams, self.distance, self.grid.resolution,
                                   cfg.max_distance, cfg.refine_truncation,
                                   cfg.refine_iterations, fitted)  # fmt: skip
        origin = np.array([*self.grid.origin, self.grid.origin_yaw])
        refined = compose(origin, fitted)
        shift = np.hypot(*(refined[:2] - pose[:2]))
        accepted = used >= cfg.min_valid_beams and shift <= cfg.refine_max_shift
        diagnostics["refined"] = bool(accepted)
        return refined if accepted else pose

    def _mapped_beams(self, pose: np.ndarray, beams: np.ndarray) -> tuple[np.ndarray, int, bool]:
        """``(beams less the short readings at pose, their count, hidden)``: hidden when fewer
        than ``min_mapped_fraction`` of the beams are left (an initialized filter only)."""
        cfg = self.config
        if cfg.short_reading_margin <= 0 or not self.position_initialized:
            return beams, 0, False
        kept, n_short = self._drop_short(pose, beams)
        return kept, n_short, kept.shape[0] < cfg.min_mapped_fraction * beams.shape[0]

    def _drop_short(self, pose: np.ndarray, beams: np.ndarray) -> tuple[np.ndarray, int]:
        """``beams`` less those ending short of the map's wall seen from ``pose``, and their
        count (the kept set may be empty)."""
        cfg = self.config
        mount = self.laser.mount if self.laser is not None else None
        sensor = np.array([0.0, 0.0] if mount is None else [mount.x, mount.y])
        in_grid, beams = self._grid_frame(pose[None, :], beams)
        short = np.empty(beams.shape[0], dtype=np.bool_)
        resolution, margin = self.grid.resolution, cfg.short_reading_margin
        count = kernels.short_beams(in_grid[0], sensor, beams, self.distance, resolution, margin,
                                    short)  # fmt: skip
        return np.ascontiguousarray(beams[~short]), int(count)

    def weigh(self, poses: np.ndarray, points: np.ndarray, range_max: float):
        """``(log p(z | x, m) (N,), beams skipped)``: the likelihood field with AMCL's beam
        skipping when ``do_beamskip`` (and more than one particle to vote)."""
        cfg = self.config
        # beam skipping drops the beams only a minority of particles explain: right for
        # clutter while tracking, but while the belief is still multimodal it silences the
        # evidence of every hypothesis but the largest one
        if not cfg.do_beamskip or poses.shape[0] < 2 or not self.position_initialized:
            return self.log_likelihood(poses, points, range_max), 0
        in_grid, points = self._grid_frame(poses, points)
        out = np.empty(in_grid.shape[0])
        skipped = kernels.beam_skip_log_weights(
            in_grid,
            points,
            self.distance,
            self.grid.resolution,
            cfg.sigma_hit,
            cfg.z_hit,
            cfg.z_rand / max(range_max, 1e-6),
            cfg.max_distance,
            cfg.beam_skip_distance,
            cfg.beam_skip_threshold,
            cfg.beam_skip_error_threshold,
            out,
        )
        return out, int(skipped)

    def _grid_frame(self, poses: np.ndarray, points: np.ndarray):
        origin = np.array([*self.grid.origin, self.grid.origin_yaw])
        in_grid = np.ascontiguousarray(between(origin[None, :], poses), dtype=np.float64)
        return in_grid, np.ascontiguousarray(points, dtype=np.float64)

    def log_likelihood(self, poses: np.ndarray, points: np.ndarray, range_max: float):
        """``log p(z | x, m)`` (N,) of base-frame end points (M, 2) for base poses (N, 3)."""
        cfg = self.config
        in_grid, points = self._grid_frame(poses, points)
        out = np.empty(in_grid.shape[0])
        kernels.likelihood_field_log_weights(
            in_grid,
            points,
            self.distance,
            self.grid.resolution,
            cfg.sigma_hit,
            cfg.z_hit,
            cfg.z_rand / max(range_max, 1e-6),
            cfg.max_distance,
            out,
        )
        return out

    def _moved(self, odom: np.ndarray) -> bool:
        """AMCL's rule: translation or rotation since the last update above the thresholds."""
        delta = between(self._update_odom, odom)
        cfg = self.config
        return bool(np.hypot(delta[0], delta[1]) >= cfg.update_min_d) or bool(
            abs(delta[2]) >= cfg.update_min_a
        )

    def _cluster_mean(self) -> np.ndarray:
        """Weighted mean (3,) of the particles near the heaviest one (the best hypothesis)."""
        weights = normalize_log_weights(self.log_weights)
        best = self.poses[int(np.argmax(weights))]
        delta = self.poses - best
        delta[:, 2] = wrap_angles(delta[:, 2])
        cfg = self.config
        near = (np.hypot(delta[:, 0], delta[:, 1]) <= cfg.cluster_radius) & (
            np.abs(delta[:, 2]) <= cfg.cluster_angle
        )
        w = weights * near
        mean = (w @ delta) / w.sum()
        return np.array([best[0] + mean[0], best[1] + mean[1], wrap_angles(best[2] + mean[2])])

    # ------------------------------------------------------------------ outputs
    def _score_scan(self, timestamp: float, points: np.ndarray, updated: bool) -> None:
        """The localization score of this scan at the reported pose, and its alarm clock.

        The match is the fraction of beams ending near a wall, less the share that crossed a
        mapped wall on the way (a wrong pose in a look-alike place ends many beams on some
        wall behind another); a filter update has just measured that share at this pose."""
        cfg = self.config
        beams = subsample(points, cfg.max_beams)
        through = self._through if updated else self._through_wall_fraction(self._pose, beams)
        match = self._hit_fraction(self._pose, beams) * (1.0 - through)
        self._score = localization_score(match, self._spread, cfg.score_spread_xy)
        if self._score >= cfg.score_alarm:
            self._low_since = None
        elif self._low_since is None:
            self._low_since = timestamp

    def _through_wall_fraction(self, pose: np.ndarray, beams: np.ndarray) -> float:
        """Fraction of ``beams`` (base frame) whose ray crosses a mapped wall more than
        ``short_reading_margin`` before its end, seen from ``pose`` (map frame)."""
        if beams.shape[0] == 0:
            return 0.0
        mount = self.laser.mount if self.laser is not None else None
        sensor = np.array([0.0, 0.0] if mount is None else [mount.x, mount.y])
        in_grid, beams = self._grid_frame(pose[None, :], beams)
        count = kernels.through_wall_beams(in_grid[0], sensor, beams, self.distance,
                                           self.grid.resolution,
                                           max(self.config.short_reading_margin, 0.1))  # fmt: skip
        return count / beams.shape[0]

    def _hit_fraction(self, pose: np.ndarray, beams: np.ndarray) -> float:
        """Fraction of ``beams`` (base frame) ending within ``score_tolerance`` of a wall."""
        in_grid, beams = self._grid_frame(pose[None, :], beams)
        cfg = self.config
        return kernels.hit_fraction(in_grid[0], beams, self.distance, self.grid.resolution,
                                    cfg.score_tolerance, cfg.max_distance)  # fmt: skip

    def _estimate(self, scan, started, updated: bool, diagnostics: dict) -> PoseEstimate:
        weights = normalize_log_weights(self.log_weights)
        skipped = "skipped" in diagnostics
        score = 0.0 if skipped else self._score
        low = self._low_since is not None and not skipped
        diagnostics.update(
            n_particles=int(self.poses.shape[0]),
            step=self.step,
            localization_score=score,
            position_initialized=self.position_initialized,
            localization_alarm=low
            and scan.timestamp - self._low_since >= self.config.score_alarm_s,
            relocalizations=self.n_relocalizations,
            local_fixes=self.n_local_fixes,
        )
        return self.intake.estimate(
            scan,
            self._pose,
            (self.poses, weights),
            n_effective(weights),
            updated,
            score,
            started,
            diagnostics,
            reference=self._pose_at_update,
        )

    def occupancy_grid(self) -> OccupancyGrid:
        """The fixed map."""
        return self.grid

    @property
    def map_version(self) -> int:
        """Constant: the map never changes."""
        return MAP_VERSION

    @property
    def tile_size(self) -> int:
        return TILE_SIZE

    def changed_tiles(self, since_version: int) -> tuple[int, list[tuple[int, int]] | None]:
        """``(version, [])`` once a client has the map, ``(version, None)`` (= all) before."""
        return MAP_VERSION, (None if since_version < MAP_VERSION else [])

    def trajectory(self) -> np.ndarray:
        """``(n, 4)`` t, x, y, theta of every scan that had odometry (map frame)."""
        return np.asarray(self._records, dtype=np.float64).reshape(-1, 4)

    def scores(self) -> np.ndarray:
        """``(n,)`` localization score in [0, 1] of each :meth:`trajectory` row."""
        return np.asarray(self._scores, dtype=np.float64)

    def particles(self) -> tuple[np.ndarray, np.ndarray]:
        """Particle poses (N, 3), moved by the odometry since the last update, and weights (N,)."""
        poses = self.poses
        if self._update_odom is not None and self._last_odom is not None:
            poses = compose(poses, between(self._update_odom, self._last_odom)[None, :])
        return poses.copy(), normalize_log_weights(self.log_weights)

    def last_scan_world(self) -> np.ndarray:
        """End points (m, 2) of the last scan in the map frame, at the reported pose."""
        return self._last_scan_world.copy()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, object]:
        """The filter and its map: numpy arrays and JSON-ready values, no code.

        The configuration, the laser, the seed and the random generator's state, the fixed map
        (log-odds and geometry), the particles and their log-weights, the reported pose, the
        trajectory and the odometry poses the next motion counts from. The odometry front-end
        is not saved: a resumed localizer waits for fresh odometry, then goes on from the saved
        particles.
        """
        grid = self.grid
        state: dict[str, object] = {
            "config": self.config.model_dump(mode="json"),
            "laser": None if self.laser is None else self.laser.to_dict(),
            "seed": self.seed,
            "rng": self.rng.bit_generator.state,
            "step": self.step,
            "n_scans": self.n_scans,
            "n_resamples": self.n_resamples,
            "force_update": self._force_update,
            "grid": {
                "resolution": grid.resolution,
                "origin": list(grid.origin),
                "origin_yaw": grid.origin_yaw,
            },
            "grid_log_odds": grid.log_odds,
            "poses": self.poses,
            "log_weights": self.log_weights,
            "pose": self._pose,
            "pose_at_update": self._pose_at_update,
            "records": self.trajectory(),
            "last_scan_world": self._last_scan_world,
            "update_odom": self._update_odom,
            "last_odom": self._last_odom,
            "recovery": {
                "averages": self.averages.state(),
                "position_initialized": self.position_initialized,
                "relocalizations": self.n_relocalizations,
                "updates_since_resample": self._updates_since_resample,
                "lost_updates": self._lost_updates,
                "low_since": self._low_since,
                "score": self._score,
                "spread": self._spread,
                "through_wall": self._through,
                "through_updates": self._through_updates,
                "local_fixes": self.n_local_fixes,
                "hidden_updates": self._hidden_updates,
                "recent_through": list(self._recent_through),
                "gradual": self._gradual,
            },
            "scores": self.scores(),
        }
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Continue from :meth:`state_dict` (of a localizer on the same map)."""
        self.rng.bit_generator.state = state["rng"]
        self.step, self.n_scans = int(state["step"]), int(state["n_scans"])
        self.n_resamples = int(state["n_resamples"])
        self.poses = np.ascontiguousarray(state["poses"])
        self.log_weights = np.array(state["log_weights"], dtype=np.float64)
        self._pose, self._pose_at_update = state["pose"], state["pose_at_update"]
        self._records = [tuple(row) for row in np.asarray(state["records"]).tolist()]
        self._last_scan_world = state["last_scan_world"]
        self._update_odom = state.get("update_odom")
        self._last_odom = state.get("last_odom")
        self._force_update = bool(state["force_update"])
        recovery = state.get("recovery")
        if isinstance(recovery, dict):  # checkpoints before issue 14 have none
            self.averages.load(recovery["averages"])
            self.position_initialized = bool(recovery["position_initialized"])
            self.n_relocalizations = int(recovery["relocalizations"])
            self._updates_since_resample = int(recovery["updates_since_resample"])
            self._lost_updates = int(recovery["lost_updates"])
            self._low_since = recovery["low_since"]
            self._score = float(recovery["score"])
            self._spread = float(recovery["spread"])
            self._through = float(recovery.get("through_wall", 0.0))
            self._through_updates = int(recovery.get("through_updates", 0))
            self.n_local_fixes = int(recovery.get("local_fixes", 0))
            self._hidden_updates = int(recovery.get("hidden_updates", 0))
            self._recent_through = [float(v) for v in recovery.get("recent_through", [])]
            self._gradual = bool(recovery.get("gradual", False))
            self._scores = np.asarray(state["scores"]).tolist()
        else:
            self.position_initialized = True
            self._scores = [0.0] * len(self._records)

    def save_checkpoint(self, path: str | Path) -> None:
        """Write :meth:`state_dict` to one compressed ``.npz``
        (:mod:`slamcore.engine.checkpoint`); :func:`slamcore.engine.build.load_localizer`
        resumes it."""
        save_state(path, LOCALIZER_CHECKPOINT, self.state_dict(), compressed=True)


def distance_field(grid: OccupancyGrid, max_distance: float) -> np.ndarray:
    """Distance (m, float32 (H, W)) from each cell to the nearest wall's surface, clamped.

    Notes
    -----
    Probabilistic Robotics 6.4: the likelihood field is precomputed once per map.
    """
    walls = np.ascontiguousarray(grid.log_odds > _logit(OCCUPIED_THRESHOLD))
    if walls.size == 0:
        return np.zeros(walls.shape, dtype=np.float32)
    squared = kernels.squared_distance_transform(walls)
    # Walls are cells, not points: a beam ends on a wall cell's face, half a cell short of its
    # centre, so the centre distance less half a cell is the distance to the wall's surface.
    distance = np.maximum(np.sqrt(squared) - 0.5, 0.0) * grid.resolution
    return np.minimum(distance, max_distance).astype(np.float32)


def _logit(probability: float) -> np.float32:
    return np.float32(np.log(probability / (1.0 - probability)))
