"""The SLAM engine: a Rao-Blackwellized particle filter with the improved proposal (GMapping).

Grisetti, Stachniss, Burgard (2007), "Improved techniques for grid mapping with
Rao-Blackwellized particle filters", IEEE T-RO 23(1). Each particle carries a pose, a weight,
its path (in a shared trajectory tree) and its map (copy-on-write tiles shared with the other
particles). A scan is processed into the filter after enough motion; between updates the pose
is tracked against the best particle's map (:mod:`slamcore.engine.tracking`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from slamcore.engine.config import EngineConfig
from slamcore.engine.motion import OdometryIncrement, OdometryMotionModel, decompose
from slamcore.engine.particles import ParticleSet
from slamcore.engine.proposal import ImprovedProposal, Refiner, ScoreWeighting, sample_grid
from slamcore.engine.resampling import Resampler, make_resampler
from slamcore.engine.tracking import PoseTracker
from slamcore.geometry import between, compose, inverse, transform_points, wrap_angles
from slamcore.types import (
    ImuSample,
    LaserScan,
    LaserSpec,
    Odometry,
    PoseEstimate,
    TimestampGuard,
)

__all__ = ["SlamEngine"]


class SlamEngine:
    """RBPF SLAM: feed odometry, IMU and scans; read poses, maps and trajectories.

    Parameters
    ----------
    config : engine configuration (defaults: GMapping's).
    laser : the LiDAR; None takes the geometry of the first scan (mount at the base origin).
    seed : seed of the engine's only random generator (same input + seed = same output).
    refine, score_weighting : optional proposal hooks (see :mod:`slamcore.engine.proposal`).
    resampler : resampling strategy; default from ``config.filter.resampling``.
    """

    def __init__(
        self,
        config: EngineConfig | None = None,
        laser: LaserSpec | None = None,
        seed: int = 0,
        *,
        refine: Refiner | None = None,
        score_weighting: ScoreWeighting | None = None,
        resampler: Resampler | None = None,
    ) -> None:
        from slamcore.fusion import make_frontend

        self.config = config or EngineConfig()
        self.laser = laser
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.frontend = make_frontend(self.config.fusion, laser)
        # Odometry and IMU may arrive out of order within the front-end's alignment window;
        # the front-end itself rejects (and counts) anything older. Scans must be in order.
        window = self.config.fusion.time.out_of_order_window_s
        self.guard = TimestampGuard(tolerances={"odometry": window, "imu": window})
        n = self.config.filter.particles
        self.maps = _make_maps(self.config, n)
        self.matcher = _make_matcher(self.config)
        self.motion = OdometryMotionModel.from_config(self.config.motion)
        proposal_cfg = self.config.proposal
        self.proposal = ImprovedProposal(
            self.motion,
            self.matcher,
            sample_grid(
                proposal_cfg.samples_per_axis, proposal_cfg.xy_step, proposal_cfg.theta_step
            ),
            np.array(
                [proposal_cfg.min_sigma_xy, proposal_cfg.min_sigma_xy, proposal_cfg.min_sigma_theta]
            ),
            likelihood_gain=self.config.filter.likelihood_gain,
            min_score=self.config.matcher.min_score,
            min_points=self.config.laser.min_valid_beams,
            refine=refine,
            score_weighting=score_weighting,
            motion_prior_scale=self.config.matcher.motion_prior,
            motion_prior_gate=self.config.matcher.motion_prior_gate,
        )
        self.resampler = resampler or make_resampler(self.config.filter.resampling)
        self.tracker = PoseTracker(
            self.matcher,
            self.config.tracking.max_points,
            self.config.laser.min_valid_beams,
            self.config.matcher.min_score,
        )
        self.degradation_monitor = None
        self.resample_refine: Refiner | None = None
        """Optional hook run on the poses right after a resampling (APSO at resampling time),
        with the scan's log-likelihood against each particle's map as the fitness."""
        if refine is None and score_weighting is None and resampler is None:
            from slamcore.engine.variants import VariantsConfig, install_variants

            if self.config.variants != VariantsConfig():
                install_variants(self, self.config.variants)
        self.particle_set = ParticleSet(n)
        # Filter bookkeeping (all of it goes into checkpoints).
        self.step = -1  # filter updates so far; -1 = no scan integrated yet
        self.n_scans = 0
        self.n_resamples = 0
        self._odom_correction = np.zeros(3)  # removes odometry jumps from the front-end's poses
        self._last_odom: np.ndarray | None = None  # corrected odometry at the previous scan
        self._update_odom = np.zeros(3)  # corrected odometry at the last filter update
        self._update_time = 0.0
        self._travel = np.zeros(2)  # |translation| m and |rotation| rad since the last update
        self._best = 0
        self._lineage_version = 0  # map version at which the best particle's lineage last changed
        self._records_t: list[float] = []  # one record per scan with a pose: time,
        self._records_step: list[int] = []  # the filter update it hangs from,
        self._records_offset: list[tuple[float, float, float]] = []  # pose relative to it
        self._last_scan_world = np.zeros((0, 2))
        self._pose = np.zeros(3)
        self._grid_cache: tuple[int, int, object] | None = None
        self._record_means = self.config.filter.trajectory == "mean"

    # ------------------------------------------------------------------ sensor input
    def add_odometry(self, odom: Odometry) -> None:
        """Feed a wheel odometry reading; timestamps must not go backwards."""
        self.guard.check("odometry", odom.timestamp)
        self.frontend.add_odometry(odom)

    def add_imu(self, imu: ImuSample) -> None:
        """Feed an IMU sample; timestamps must not go backwards."""
        self.guard.check("imu", imu.timestamp)
        self.frontend.add_imu(imu)

    def add_scan(self, scan: LaserScan) -> PoseEstimate:
        """Process one scan; every scan gets a pose estimate (see :class:`PoseEstimate`)."""
        started = time.perf_counter()
        self._check_scan(scan)
        self.n_scans += 1
        self.frontend.observe_scan(scan, self.laser)
        odom_pose = self.frontend.pose_at(scan.timestamp)
        points, n_usable = self._scan_points(scan)
        diagnostics: dict[str, object] = {"usable_beams": n_usable}
        if odom_pose is None:
            diagnostics["skipped"] = "no_odometry"
            return self._estimate(scan, started, False, 0.0, diagnostics)
        odom = self._corrected_odometry(odom_pose.as_array(), diagnostics)
        if n_usable < self.config.laser.min_valid_beams:
            diagnostics["skipped"] = "too_few_valid_beams"
        if self.step < 0:
            if "skipped" in diagnostics:
                return self._estimate(scan, started, False, 0.0, diagnostics)
            return self._initialize(scan, odom, started, diagnostics)
        u = decompose(self._update_odom, odom)
        if "skipped" not in diagnostics and self._update_due(scan.timestamp):
            score = self._filter_update(scan, odom, u, points, diagnostics)
            return self._estimate(scan, started, True, score, diagnostics)
        score = self._track(scan.timestamp, u, points, diagnostics)
        return self._estimate(scan, started, False, score, diagnostics)

    # ------------------------------------------------------------------ the filter
    def _initialize(self, scan, odom, started, diagnostics) -> PoseEstimate:
        """First scan: every particle starts at the odometry pose with this scan as its map."""
        self.particle_set.poses[:] = odom
        self.particle_set.record(step=0)
        self._integrate(scan)
        self.step = 0
        self._start_update_interval(odom, scan.timestamp)
        self._record(
            scan.timestamp, self.particle_set.poses[self._best], self._scan_points(scan)[0]
        )
        return self._estimate(scan, started, True, 0.0, diagnostics)

    def _filter_update(self, scan, odom, u: OdometryIncrement, points, diagnostics) -> float:
        """One RBPF step: predict, match, weigh (improved proposal), resample if needed, map."""
        particles = self.particle_set
        # predict + scan-match + weigh: the improved proposal (Grisetti 2007, section III)
        proposal = self.proposal.propose(self.maps, particles.poses, u, points, self.rng)
        particles.poses = proposal.poses
        particles.log_weights = particles.log_weights + proposal.log_weight_increment
        particles.log_weights -= particles.log_weights.max()
        self.step += 1
        particles.record(self.step, proposal.means if self._record_means else None)
        diagnostics.update(proposal.diagnostics)
        # adaptive resampling (section IV): only when N_eff drops below the threshold
        n_eff = particles.n_effective()
        parents = np.arange(len(particles))
        threshold = self.config.filter.resample_threshold * len(particles)
        if n_eff < threshold:
            parents = np.asarray(self.resampler(particles.weights(), self.rng), dtype=np.int64)
            particles.resample(parents)
            self.maps.resample(parents)
            self.n_resamples += 1
            if self.resample_refine is not None:
                particles.poses = self._refine_after_resampling(particles.poses, points)
        diagnostics["resampled"] = bool(n_eff < threshold)
        diagnostics["n_effective_before_resampling"] = n_eff
        # integrate the scan into every particle's map
        self._integrate(scan)
        particles.prune_tree()
        self._follow_best(parents)
        self._start_update_interval(odom, scan.timestamp)
        self._record(scan.timestamp, particles.tree.pose[particles.nodes[self._best]], points)
        return float(proposal.match_scores[parents[self._best]])

    def _refine_after_resampling(self, poses: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Run :attr:`resample_refine` on the resampled poses (copies share their parent's map).

        The moved poses are where this scan goes into each map and where the next update starts;
        the trajectory keeps this update's proposal means.
        """

        def fitness(candidates: np.ndarray) -> np.ndarray:
            return self.proposal.log_likelihood(self.maps, candidates[:, None, :], points)[:, 0]

        moved = np.asarray(self.resample_refine(poses, fitness, self.rng), dtype=np.float64)
        return np.ascontiguousarray(moved)

    def _track(self, timestamp: float, u: OdometryIncrement, points, diagnostics) -> float:
        """Between updates: best particle's pose + odometry, refined against its map."""
        guess = compose(self.particle_set.poses[self._best], u.as_pose())
        score, pose = 0.0, guess
        if self.config.tracking.enabled and "skipped" not in diagnostics:
            result = self.tracker.track(self.maps, self._best, guess, points)
            pose, score = result.pose, result.score
            diagnostics["tracking_matched"] = result.matched
        self._record(timestamp, pose, points)
        return score

    def _update_due(self, timestamp: float) -> bool:
        """GMapping's rule: enough travel, enough turning, or (optionally) enough time."""
        cfg = self.config.filter
        if self._travel[0] >= cfg.linear_update or self._travel[1] >= cfg.angular_update:
            return True
        return cfg.temporal_update > 0 and timestamp - self._update_time >= cfg.temporal_update

    def _start_update_interval(self, odom: np.ndarray, timestamp: float) -> None:
        self._update_odom = odom.copy()
        self._update_time = timestamp
        self._travel[:] = 0.0

    def _integrate(self, scan: LaserScan) -> None:
        """Insert the scan into every particle's map at its laser pose."""
        sensor_poses = compose(self.particle_set.poses, self._laser_mount()[None, :])
        cfg = self.config.laser
        range_max = min(scan.range_max, cfg.max_range or np.inf)
        ranges = np.asarray(scan.ranges, dtype=np.float32)
        with np.errstate(invalid="ignore"):
            too_long = ranges > cfg.max_usable_range
            zero = ranges <= 0.0  # many LiDARs report "no return" as 0 (GMapping skips them)
        if too_long.any() or zero.any():
            ranges = np.where(too_long, np.float32(np.inf), ranges)
            ranges = np.where(zero, np.float32(np.nan), ranges)
        self.maps.insert_scans(
            sensor_poses,
            ranges,
            self.laser.angles(),
            scan.range_min,
            range_max,
            min(cfg.max_clear_range, cfg.max_usable_range),
        )

    def _follow_best(self, parents: np.ndarray) -> None:
        """Track the best particle; a change of lineage invalidates map deltas."""
        best = self.particle_set.best()
        if parents[best] != self._best:
            self._lineage_version = self.maps.version
        self._best = best

    # ------------------------------------------------------------------ input checks
    def _check_scan(self, scan: LaserScan) -> None:
        if self.laser is None:
            self.laser = LaserSpec(
                scan.n_beams, scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max
            )
        self.laser.check(scan)
        self.guard.check("scan", scan.timestamp)

    def _corrected_odometry(self, raw: np.ndarray, diagnostics: dict) -> np.ndarray:
        """Front-end pose with huge jumps removed (a jump is taken as no motion, and reported)."""
        odom = compose(self._odom_correction, raw)
        if self._last_odom is not None:
            step = between(self._last_odom, odom)
            distance, turn = float(np.hypot(step[0], step[1])), abs(float(step[2]))
            cfg = self.config.filter
            if distance > cfg.huge_jump_translation or turn > cfg.huge_jump_rotation:
                diagnostics["odometry_jump"] = {"translation": distance, "rotation": turn}
                self._odom_correction = compose(self._last_odom, inverse(raw))
                odom = self._last_odom.copy()
                distance = turn = 0.0
            self._travel += (distance, turn)
        self._last_odom = odom
        return odom

    def _laser_points(self, scan: LaserScan) -> np.ndarray:
        """Usable end points in the laser frame (m, 2)."""
        mask = scan.valid_mask()
        cfg = self.config.laser
        with np.errstate(invalid="ignore"):
            mask &= (scan.ranges <= cfg.max_usable_range) & (scan.ranges > 0.0)
            if cfg.max_range is not None:
                mask &= scan.ranges < cfg.max_range
        r = scan.ranges[mask].astype(np.float64)
        a = scan.angles()[mask]
        return np.column_stack((r * np.cos(a), r * np.sin(a)))

    def _scan_points(self, scan: LaserScan) -> tuple[np.ndarray, int]:
        """Usable end points in the base frame (m, 2) and their count."""
        points = transform_points(self._laser_mount(), self._laser_points(scan))
        return np.ascontiguousarray(points), int(points.shape[0])

    def _laser_mount(self) -> np.ndarray:
        """Laser pose in the base frame (3,): the front-end's online estimate when it has one."""
        mount = self.laser.mount
        if self.config.fusion.extrinsics.online_estimation:
            mount = getattr(self.frontend, "mount", None) or mount
        return mount.as_array() if hasattr(mount, "as_array") else np.asarray(mount, dtype=float)

    # ------------------------------------------------------------------ outputs
    def _record(self, timestamp: float, pose: np.ndarray, points: np.ndarray) -> None:
        """Remember the scan's pose relative to the best particle's node of this update."""
        particles = self.particle_set
        offset = between(particles.tree.pose[particles.nodes[self._best]], pose)
        self._records_t.append(float(timestamp))
        self._records_step.append(self.step)
        self._records_offset.append((float(offset[0]), float(offset[1]), float(offset[2])))
        self._pose = np.asarray(pose, dtype=np.float64).copy()
        self._last_scan_world = transform_points(self._pose, points)

    def _estimate(self, scan, started, updated, score, diagnostics) -> PoseEstimate:
        poses, weights = self.particle_set.poses, self.particle_set.weights()
        diagnostics["n_particles"] = len(self.particle_set)
        diagnostics["step"] = self.step
        front = getattr(self.frontend, "diagnostics", None)
        if front is not None:
            diagnostics["frontend"] = front()
        monitor = self.degradation_monitor
        if monitor is not None and monitor.history:
            diagnostics["degradation"] = monitor.history[-1]
        sensor_weights = dict(self.frontend.sensor_weights())
        sensor_weights["lidar"] = float(diagnostics["usable_beams"]) / max(scan.n_beams, 1)
        pose = self._pose
        return PoseEstimate(
            timestamp=scan.timestamp,
            x=float(pose[0]),
            y=float(pose[1]),
            theta=float(pose[2]),
            covariance=cloud_covariance(poses, weights),
            n_effective=self.particle_set.n_effective(),
            updated=updated,
            match_score=float(score),
            elapsed_s=time.perf_counter() - started,
            sensor_weights=sensor_weights,
            diagnostics=diagnostics,
        )

    def occupancy_grid(self):
        """The best particle's map as a dense :class:`slamcore.grid.OccupancyGrid`."""
        key = (self.maps.version, self._best)
        if self._grid_cache is None or self._grid_cache[:2] != key:
            self._grid_cache = (*key, self.maps.to_grid(self._best))
        return self._grid_cache[2]

    @property
    def map_version(self) -> int:
        """Increases whenever the best particle's map may have changed."""
        return int(self.maps.version)

    @property
    def tile_size(self) -> int:
        return int(self.maps.tile_size)

    def changed_tiles(self, since_version: int) -> tuple[int, list[tuple[int, int]] | None]:
        """``(version, tiles (tx, ty) of the best map changed since then, or None = all)``."""
        version = self.map_version
        if since_version < self._lineage_version:
            return version, None
        return version, self.maps.changed_tiles(self._best, since_version)

    def trajectory(self) -> np.ndarray:
        """``(n, 4)`` t, x, y, theta of every scan, along the best particle's (smoothed) path."""
        if not self._records_t or self.step < 0:
            return np.zeros((0, 4))
        _, path_poses = self.particle_set.path(self._best)
        steps = np.asarray(self._records_step, dtype=np.int64)
        anchors = path_poses[np.maximum(steps, 0)]
        poses = compose(anchors, np.asarray(self._records_offset, dtype=np.float64))
        return np.column_stack((np.asarray(self._records_t), poses))

    def particles(self) -> tuple[np.ndarray, np.ndarray]:
        """Particle poses (N, 3) and normalized weights (N,)."""
        return self.particle_set.poses.copy(), self.particle_set.weights()

    def last_scan_world(self) -> np.ndarray:
        """End points (m, 2) of the last integrated scan in the map frame (best particle)."""
        return self._last_scan_world.copy()

    def save_checkpoint(self, path: str | Path) -> None:
        """Write the whole filter state to one ``.npz`` file (see :mod:`.checkpoint`)."""
        from slamcore.engine.checkpoint import save_checkpoint

        save_checkpoint(self, path)

    @classmethod
    def load_checkpoint(cls, path: str | Path, **hooks) -> SlamEngine:
        """Rebuild an engine from :meth:`save_checkpoint`; it continues exactly where it was."""
        from slamcore.engine.checkpoint import load_checkpoint

        return load_checkpoint(path, **hooks)


def cloud_covariance(poses: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted covariance (3, 3) of poses (N, 3) about their weighted mean (heading wrapped)."""
    reference = poses[int(np.argmax(weights))]
    delta = poses - reference
    delta[:, 2] = wrap_angles(delta[:, 2])
    mean = weights @ delta
    centred = delta - mean
    return (centred * weights[:, None]).T @ centred


def _make_maps(config: EngineConfig, n: int):
    from slamcore.engine.tilemap import TiledMapSet

    m = config.map
    return TiledMapSet(n, m.resolution, m.tile_size, m.l_occ, m.l_free, m.l_min, m.l_max)


def _make_matcher(config: EngineConfig):
    from slamcore.engine.matcher import ScanMatcher

    m = config.matcher
    return ScanMatcher(
        method=m.method,
        levels=m.levels,
        max_iterations=m.max_iterations,
        max_match_points=m.max_match_points,
        max_score_points=m.max_score_points,
        likelihood_model=m.likelihood_model,
        likelihood_level=m.likelihood_level,
        likelihood_sigma=m.sigma,
        likelihood_window=m.kernel_size,
        occupied_log_odds=m.occupied_log_odds,
        min_valid_beams=config.laser.min_valid_beams,
        min_score=m.min_score,
        max_correction=(m.max_correction_translation, m.max_correction_rotation),
        hill_linear_step=m.lstep,
        hill_angular_step=m.astep,
        hill_refinements=m.iterations,
    )
