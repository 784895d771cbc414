"""The SLAM engine: a Rao-Blackwellized particle filter with the improved proposal (GMapping).

Grisetti, Stachniss, Burgard (2007), "Improved techniques for grid mapping with
Rao-Blackwellized particle filters", IEEE T-RO 23(1). Each particle carries a pose, a weight,
its path (in a shared trajectory tree) and its map (copy-on-write tiles shared with the other
particles). A scan is processed into the filter after enough motion; between updates the pose
is tracked against the best particle's map (:mod:`slamcore.engine.tracking`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slamcore.degradation.monitor import DegradationMonitor
from slamcore.engine.background import UpdateInFlight, run_in_thread
from slamcore.engine.checkpoint import save_state
from slamcore.engine.config import EngineConfig
from slamcore.engine.intake import IntakeInput, SensorIntake
from slamcore.engine.loop_closing import LoopClosing, ScanInsert
from slamcore.engine.motion import OdometryIncrement, decompose
from slamcore.engine.particles import ParticleSet
from slamcore.engine.proposal import ImprovedProposal, Refiner
from slamcore.engine.resampling import Resampler
from slamcore.engine.tilemap import TiledMapSet
from slamcore.engine.tracking import PoseTracker
from slamcore.geometry import between, compose, inverse, transform_points
from slamcore.state import prefixed, section
from slamcore.types import LaserScan, PoseEstimate

__all__ = ["SlamEngine", "UpdateRule", "ENGINE_CHECKPOINT"]

ENGINE_CHECKPOINT = "slam_engine"


@dataclass(frozen=True)
class UpdateRule:
    """When a scan goes into the filter and when odometry is not trusted (GMapping's rule).

    A scan is processed after ``linear`` m of travel or ``angular`` rad of turning since the last
    update, or after ``temporal`` s (<= 0 = off). An odometry step longer than
    ``jump_translation`` m or turning more than ``jump_rotation`` rad is a jump: taken as no
    motion, and reported.
    """

    linear: float = 0.5
    angular: float = 0.25
    temporal: float = -1.0
    jump_translation: float = 5.0
    jump_rotation: float = 2.0


class SlamEngine(IntakeInput):
    """RBPF SLAM: feed odometry, IMU and scans; read poses, maps and trajectories.

    Build one with :func:`slamcore.engine.build.build_engine`; the constructor takes the parts.

    Parameters
    ----------
    maps : every particle's map (its particle count is the filter's).
    proposal : the improved proposal (scan matcher, motion model and hooks inside).
    resampler : the resampling strategy.
    intake : sensor input: front-end, laser, timestamp checks, usable end points.
    tracker : pose tracking between filter updates; None = odometry only.
    rule : when a scan is processed (:class:`UpdateRule`).
    min_valid_beams : a scan with fewer usable end points is not matched or integrated.
    resample_threshold : resample when ``N_eff < resample_threshold * N``.
    record_means : the trajectory holds the proposal means (True) or the drawn poses.
    resample_refine : optional hook run on the poses right after a resampling (APSO at
        resampling time), with the scan's log-likelihood against each map as the fitness.
    degradation_monitor : the proposal's match observer, when there is one; its degree goes
        into ``estimate.diagnostics["degradation"]``.
    loop_closing : loop closure on a pose graph (:mod:`slamcore.engine.loop_closing`); None =
        the particle filter alone, as GMapping.
    seed : seed of the engine's only random generator (same input + seed = same output).
    config : the configuration the parts were built from, kept for checkpoints.
    """

    def __init__(
        self,
        maps: TiledMapSet,
        proposal: ImprovedProposal,
        resampler: Resampler,
        intake: SensorIntake,
        tracker: PoseTracker | None = None,
        *,
        rule: UpdateRule | None = None,
        min_valid_beams: int = 10,
        resample_threshold: float = 0.3,
        record_means: bool = True,
        resample_refine: Refiner | None = None,
        degradation_monitor: DegradationMonitor | None = None,
        loop_closing: LoopClosing | None = None,
        seed: int = 0,
        config: EngineConfig | None = None,
    ) -> None:
        self.config = config
        self.maps = maps
        self.proposal = proposal
        self.resampler = resampler
        self.intake = intake
        self.tracker = tracker
        self.rule = rule or UpdateRule()
        self.min_valid_beams = int(min_valid_beams)
        self.resample_threshold = float(resample_threshold)
        self.resample_refine = resample_refine
        self.degradation_monitor = degradation_monitor
        self.loop_closing = loop_closing
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.particle_set = ParticleSet(maps.n_particles)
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
        self._flight: UpdateInFlight | None = None  # a filter update running in its thread
        self.background_updates = False
        self._update_nice = 0  # CPU priority offset of the update thread (background.py)
        self._grid_cache: tuple[int, int, object] | None = None
        self._record_means = bool(record_means)

    # ------------------------------------------------------------------ sensor input
    def add_scan(self, scan: LaserScan) -> PoseEstimate:
        """Process one scan; every scan gets a pose estimate (see :class:`PoseEstimate`)."""
        return self._add_scan(scan, defer=False)[0]

    def add_scan_deferred(
        self, scan: LaserScan
    ) -> tuple[PoseEstimate, Callable[[], PoseEstimate] | None]:
        """Process one scan, but leave its filter update, if it triggers one, for later.

        Returns ``(estimate, finish)``. Without a filter update ``finish`` is None and this is
        :meth:`add_scan`. With one, ``estimate`` is the tracked pose (best particle's pose plus
        odometry, matched against its map, as between updates; ``updated`` False,
        ``diagnostics["filter_update"] = "pending"``) and ``finish()`` runs the update and
        returns the estimate :meth:`add_scan` would have returned. Call ``finish`` before
        giving the engine anything else: the engine then is exactly where :meth:`add_scan`
        would have left it (the tracked pose is not kept in the trajectory).
        """
        return self._add_scan(scan, defer=True)

    def set_background_updates(self, enabled: bool, nice: int = 0) -> bool:
        """Run deferred filter updates in a thread of their own (:mod:`.background`).

        Then :meth:`add_scan_deferred` starts the update itself and returns no ``finish``; the
        next scans are tracked while it runs, against the best map as it was before, and are
        corrected by the update's own correction when it lands (at the next call that needs the
        filter: a map, a checkpoint, :meth:`wait_for_update`). The poses differ from
        :meth:`add_scan`'s by how much the update moved its scan; the filter and the maps do
        not, unless an update falls due while the last one still runs: it is then postponed to
        the first scan after that one has landed (``diagnostics["filter_update"] =
        "postponed"``), so that a robot never waits for its filter.
        Not with loop closure (its corrections rebuild the maps): returns whether it is on.
        ``nice`` > 0 runs the update thread at that lower CPU priority (Linux), so that on a
        busy machine the tracking of the next scans comes first.
        """
        self._land(wait=True)
        self.background_updates = bool(enabled) and self.loop_closing is None
        self._update_nice = max(int(nice), 0)
        return self.background_updates

    def _add_scan(self, scan: LaserScan, defer: bool):
        started = time.perf_counter()
        self._land(wait=False)
        taken = self.intake.take_scan(scan)
        self.n_scans += 1
        points = taken.points
        diagnostics: dict[str, object] = {"usable_beams": taken.n_usable}
        if taken.odom_pose is None:
            diagnostics["skipped"] = "no_odometry"
            return self._estimate(scan, started, False, 0.0, diagnostics), None
        odom = self._corrected_odometry(taken.odom_pose, diagnostics)
        if taken.n_usable < self.min_valid_beams:
            diagnostics["skipped"] = "too_few_valid_beams"
        if self.step < 0:
            if "skipped" in diagnostics:
                return self._estimate(scan, started, False, 0.0, diagnostics), None
            return self._initialize(scan, odom, points, started, diagnostics), None
        u = decompose(self._update_odom, odom)
        if "skipped" not in diagnostics and self._update_due(scan.timestamp):
            if self._flight is not None and self.background_updates:
                # One update at a time, and a robot never waits for one: this scan is tracked
                # and the update comes with the first scan after the running one has landed.
                diagnostics["filter_update"] = "postponed"
                score = self._track(scan.timestamp, u, points, diagnostics)
                return self._estimate(scan, started, False, score, diagnostics), None
            self._land(wait=True)
            if defer and self.background_updates:
                return self._update_in_background(scan, odom, u, points, diagnostics, started)
            if defer:
                return self._track_then_update(scan, odom, u, points, diagnostics, started)
            score = self._filter_update(scan, odom, u, points, diagnostics)
            return self._estimate(scan, started, True, score, diagnostics), None
        score = self._track(scan.timestamp, u, points, diagnostics)
        return self._estimate(scan, started, False, score, diagnostics), None

    def _track_then_update(self, scan, odom, u, points, diagnostics, started):
        """The tracked estimate now, and the filter update as a callable (add_scan_deferred)."""
        tracked = dict(diagnostics, filter_update="pending")
        score = self._track(scan.timestamp, u, points, tracked)
        estimate = self._estimate(scan, started, False, score, tracked)

        def finish() -> PoseEstimate:
            # The update records this scan's pose itself: forget the tracked one.
            for records in (self._records_t, self._records_step, self._records_offset):
                records.pop()
            update_started = time.perf_counter()
            update_score = self._filter_update(scan, odom, u, points, diagnostics)
            return self._estimate(scan, update_started, True, update_score, diagnostics)

        return estimate, finish

    def wait_for_update(self) -> None:
        """Wait for a background update that is running, and take it in."""
        self._land(wait=True)

    def _update_in_background(self, scan, odom, u, points, diagnostics, started):
        """Answer with the tracked pose, freeze what tracking needs, start the update's thread."""
        tracked = dict(diagnostics, filter_update="pending")
        score = self._track(scan.timestamp, u, points, tracked)
        estimate = self._estimate(scan, started, False, score, tracked)
        for records in (self._records_t, self._records_step, self._records_offset):
            records.pop()  # landing records this scan at the update's pose
        particles = self.particle_set
        flight = UpdateInFlight(
            self._pose.copy(), float(scan.timestamp), self.maps.snapshot(self._best),
            particles.poses.copy(), particles.weights(), particles.n_effective(), self.step,
            self.maps.version, particles.path(self._best)[1].copy(),
        )  # fmt: skip
        # The interval restarts now, in this thread: the scans tracked meanwhile count travel.
        self._start_update_interval(odom, scan.timestamp)
        flight.future = run_in_thread(
            lambda: self._filter_step(scan, u, points, diagnostics),
            "slam-update",
            nice=self._update_nice,
        )
        self._flight = flight
        return estimate, None

    def _land(self, wait: bool) -> None:
        """Take a finished background update in (``wait``: wait for it first).

        Records its scan at the update's pose and every scan tracked meanwhile moved by the
        same correction, then re-raises the update's exception, if it had one.
        """
        flight = self._flight
        if flight is None or not (wait or flight.future.done()):
            return
        error = flight.future.exception()
        self._flight = None
        particles = self.particle_set
        node = particles.tree.pose[particles.nodes[self._best]]
        correction = np.zeros(3) if error else compose(node, inverse(flight.anchor))
        for stamp, pose in [(flight.timestamp, flight.anchor), *flight.records]:
            offset = between(node, compose(correction, pose))
            self._records_t.append(stamp)
            self._records_step.append(self.step)
            self._records_offset.append((float(offset[0]), float(offset[1]), float(offset[2])))
        self._pose = compose(correction, self._pose)
        self._last_scan_world = transform_points(correction, self._last_scan_world)
        if error is not None:
            raise error

    # ------------------------------------------------------------------ the filter
    def _initialize(self, scan, odom, points, started, diagnostics) -> PoseEstimate:
        """First scan: every particle starts at the odometry pose with this scan as its map."""
        self.particle_set.poses[:] = odom
        self.particle_set.record(step=0)
        # One insertion, then every particle shares its tiles: the same maps as inserting at
        # every (equal) pose, at 1/N of the cost (the scans of many robots starting together).
        insert = self._integrate(scan, particles=np.zeros(1, dtype=np.int64))
        self.maps.resample(np.zeros(len(self.particle_set), dtype=np.int64))
        self.step = 0
        self._start_update_interval(odom, scan.timestamp)
        self._record(scan.timestamp, self.particle_set.poses[self._best], points)
        self._close_loops(scan.timestamp, points, insert, diagnostics)
        return self._estimate(scan, started, True, 0.0, diagnostics)

    def _filter_update(self, scan, odom, u: OdometryIncrement, points, diagnostics) -> float:
        """One RBPF step (:meth:`_filter_step`), then the records and loop closure."""
        score, insert = self._filter_step(scan, u, points, diagnostics)
        particles = self.particle_set
        self._start_update_interval(odom, scan.timestamp)
        self._record(scan.timestamp, particles.tree.pose[particles.nodes[self._best]], points)
        # loop closure on the pose graph (Hess et al. 2016): node, search, optimize, correct
        self._close_loops(scan.timestamp, points, insert, diagnostics)
        return score

    def _filter_step(self, scan, u: OdometryIncrement, points, diagnostics):
        """Predict, match, weigh (improved proposal), resample if needed, map; ``(score, insert)``.

        Touches only the particles, the maps, the random generator and the best index (what a
        background update owns while it runs).
        """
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
        threshold = self.resample_threshold * len(particles)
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
        insert = self._integrate(scan)
        particles.prune_tree()
        self._follow_best(parents)
        return float(proposal.match_scores[parents[self._best]]), insert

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
        """Between updates: best particle's pose + odometry, refined against its map.

        While a background update runs: the update scan's tracked pose + odometry, against the
        frozen copy of the best map (:class:`UpdateInFlight`).
        """
        flight = self._flight
        if flight is None:
            maps, best, base = self.maps, self._best, self.particle_set.poses[self._best]
        else:
            maps, best, base = flight.maps, 0, flight.anchor
            diagnostics.setdefault("filter_update", "running")
        guess = compose(base, u.as_pose())
        score, pose = 0.0, guess
        if self.tracker is not None and "skipped" not in diagnostics:
            result = self.tracker.track(maps, best, guess, points)
            pose, score = result.pose, result.score
            diagnostics["tracking_matched"] = result.matched
        if flight is None:
            self._record(timestamp, pose, points)
        else:
            flight.records.append((float(timestamp), np.asarray(pose, dtype=np.float64).copy()))
            self._pose = np.asarray(pose, dtype=np.float64).copy()
            self._last_scan_world = transform_points(self._pose, points)
        return score

    def _update_due(self, timestamp: float) -> bool:
        """GMapping's rule: enough travel, enough turning, or (optionally) enough time."""
        rule = self.rule
        if self._travel[0] >= rule.linear or self._travel[1] >= rule.angular:
            return True
        return rule.temporal > 0 and timestamp - self._update_time >= rule.temporal

    def _start_update_interval(self, odom: np.ndarray, timestamp: float) -> None:
        self._update_odom = odom.copy()
        self._update_time = timestamp
        self._travel[:] = 0.0

    def _integrate(self, scan: LaserScan, particles: np.ndarray | None = None) -> ScanInsert:
        """Insert the scan into every particle's map (or ``particles``') at its laser pose;
        returns what went in."""
        insert = self._scan_insert(scan)
        sensor_poses = compose(self.particle_set.poses, self.intake.mount()[None, :])
        self.maps.insert_scans(
            sensor_poses,
            insert.ranges,
            self.laser.angles(),
            insert.range_min,
            insert.range_max,
            insert.max_clear_range,
            particles=particles,
            max_free_range=insert.max_free_range,
        )
        return insert

    def _scan_insert(self, scan: LaserScan) -> ScanInsert:
        """The scan's ranges and insertion limits as the maps take them (REP 117 no-returns)."""
        limits = self.intake.limits
        ranges = np.asarray(scan.ranges, dtype=np.float32)
        with np.errstate(invalid="ignore"):
            too_long = ranges > limits.max_usable_range
            zero = ranges <= 0.0  # many LiDARs report "no return" as 0 (GMapping skips them)
        if too_long.any() or zero.any():
            ranges = np.where(too_long, np.float32(np.inf), ranges)
            ranges = np.where(zero, np.float32(np.nan), ranges)
        return ScanInsert(
            ranges,
            scan.range_min,
            min(scan.range_max, limits.max_range or np.inf),
            min(limits.max_clear_range, limits.max_usable_range),
            limits.max_free_range,
        )

    def _close_loops(self, timestamp, points, insert: ScanInsert, diagnostics) -> None:
        """Add this update's node to the pose graph; apply an optimization that is ready."""
        closing = self.loop_closing
        if closing is None:
            return
        particles = self.particle_set
        node_pose = particles.tree.pose[particles.nodes[self._best]]
        closing.add_node(timestamp, node_pose, points, insert, self.intake.mount())
        correction = closing.ready()
        if correction is not None:
            self._apply_correction(correction)
        diagnostics["loop_closure"] = closing.diagnostics()

    def _apply_correction(self, correction) -> None:
        """Move the filter onto an optimized graph (see :mod:`slamcore.engine.loop_closing`).

        Each node's correction (its optimized pose against its pose before) moves the best
        particle's pose of that update; updates after the optimized snapshot move with the
        latest one. That path becomes every particle's history and the map is rebuilt on it.
        """
        closing = self.loop_closing
        closing.closer.apply(correction)
        particles = self.particle_set
        _, path = particles.path(self._best)
        if not closing.significant(correction) or path.shape[0] != closing.closer.n_nodes:
            return  # the graph took it; particles and maps stay as they are
        n = correction.poses.shape[0]
        transform = correction.transform
        node_moves = compose(correction.poses, inverse(correction.previous_poses))
        path = np.concatenate((compose(node_moves, path[:n]), compose(transform, path[n:])))
        particles.share_path(path, compose(transform, particles.poses))
        self.maps = closing.rebuild(self.maps, path, self.laser.angles())
        closing.corrections += 1
        self._best = 0
        self._lineage_version = self.maps.version
        self._grid_cache = None
        self._pose = compose(transform, self._pose)
        self._last_scan_world = transform_points(transform, self._last_scan_world)

    def _follow_best(self, parents: np.ndarray) -> None:
        """Track the best particle; a change of lineage invalidates map deltas."""
        best = self.particle_set.best()
        if parents[best] != self._best:
            self._lineage_version = self.maps.version
        self._best = best

    # ------------------------------------------------------------------ odometry
    def _corrected_odometry(self, raw: np.ndarray, diagnostics: dict) -> np.ndarray:
        """Front-end pose with huge jumps removed (a jump is taken as no motion, and reported)."""
        odom = compose(self._odom_correction, raw)
        if self._last_odom is not None:
            step = between(self._last_odom, odom)
            distance, turn = float(np.hypot(step[0], step[1])), abs(float(step[2]))
            rule = self.rule
            if distance > rule.jump_translation or turn > rule.jump_rotation:
                diagnostics["odometry_jump"] = {"translation": distance, "rotation": turn}
                self._odom_correction = compose(self._last_odom, inverse(raw))
                odom = self._last_odom.copy()
                distance = turn = 0.0
            self._travel += (distance, turn)
        self._last_odom = odom
        return odom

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
        flight = self._flight  # while an update runs, the filter as it was before it
        if flight is None:
            particles = self.particle_set
            cloud, n_effective = (particles.poses, particles.weights()), particles.n_effective()
            step = self.step
        else:
            cloud, n_effective, step = (
                (flight.poses, flight.weights),
                flight.n_effective,
                flight.step,
            )
        diagnostics["n_particles"] = len(cloud[1])
        diagnostics["step"] = step
        monitor = self.degradation_monitor
        if monitor is not None and monitor.history:
            diagnostics["degradation"] = monitor.history[-1]
        return self.intake.estimate(
            scan,
            self._pose,
            cloud,
            n_effective,
            updated,
            score,
            started,
            diagnostics,
        )

    def occupancy_grid(self):
        """The best particle's map as a dense :class:`slamcore.grid.OccupancyGrid`."""
        self._land(wait=True)
        key = (self.maps.version, self._best)
        if self._grid_cache is None or self._grid_cache[:2] != key:
            self._grid_cache = (*key, self.maps.to_grid(self._best))
        return self._grid_cache[2]

    @property
    def map_version(self) -> int:
        """Increases whenever the best particle's map may have changed (not before a
        background update has landed)."""
        flight = self._flight
        return int(self.maps.version if flight is None else flight.version)

    @property
    def tile_size(self) -> int:
        return int(self.maps.tile_size)

    def changed_tiles(self, since_version: int) -> tuple[int, list[tuple[int, int]] | None]:
        """``(version, tiles (tx, ty) of the best map changed since then, or None = all)``."""
        self._land(wait=True)
        version = self.map_version
        if since_version < self._lineage_version:
            return version, None
        return version, self.maps.changed_tiles(self._best, since_version)

    def trajectory(self) -> np.ndarray:
        """``(n, 4)`` t, x, y, theta of every scan, along the best particle's (smoothed) path.

        While a background update runs: the path as it was before, then the poses answered
        since (does not wait for the update).
        """
        flight = self._flight
        if flight is None:
            if not self._records_t or self.step < 0:
                return np.zeros((0, 4))
            _, path_poses = self.particle_set.path(self._best)
        else:
            path_poses = flight.path_poses
        steps = np.asarray(self._records_step, dtype=np.int64)
        anchors = path_poses[np.maximum(steps, 0)]
        offsets = np.asarray(self._records_offset, dtype=np.float64).reshape(-1, 3)
        rows = np.column_stack((np.asarray(self._records_t), compose(anchors, offsets)))
        if flight is None:
            return rows
        since = [(flight.timestamp, *flight.anchor), *((t, *pose) for t, pose in flight.records)]
        return np.vstack((rows, np.asarray(since, dtype=np.float64)))

    def memory_bytes(self) -> int:
        """Bytes the map state holds now: live map tiles, tile tables, the pose graph.

        Does not wait for a background update: then the counts are read while it runs.
        """
        maps = self.maps.memory_breakdown()
        live = (maps["shared_tiles"] + maps["exclusive_tiles"]) * maps["tile_bytes"]
        graph = 0 if self.loop_closing is None else self.loop_closing.memory_bytes()
        return int(live + maps["table_bytes"] + graph)

    def reduce_particles(self, count: int) -> int:
        """Keep only the ``count`` heaviest particles (their maps' tiles are freed for reuse).

        What a session does when its memory reaches its cap: fewer hypotheses, the same map.
        Returns the new particle count.
        """
        self._land(wait=True)
        count = int(count)
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        particles = self.particle_set
        if count >= len(particles):
            return len(particles)
        order = np.argsort(-particles.log_weights, kind="stable")
        keep = np.sort(order[:count])
        if self._best not in keep:
            keep[0] = self._best
            keep = np.sort(keep)
        particles.resample(keep)
        self.maps.resample(keep)
        self._best = int(np.flatnonzero(keep == self._best)[0])
        self._lineage_version = self.maps.version
        self._grid_cache = None
        return count

    def loop_segments(self) -> np.ndarray:
        """``(anchor xy, node xy)`` (k, 2, 2) of every accepted loop closure, map frame."""
        if self.loop_closing is None:
            return np.zeros((0, 2, 2))
        self._land(wait=True)
        return self.loop_closing.loop_segments()

    def particles(self) -> tuple[np.ndarray, np.ndarray]:
        """Particle poses (N, 3) and normalized weights (N,) (before a running update)."""
        flight = self._flight
        if flight is not None:
            return flight.poses.copy(), flight.weights.copy()
        return self.particle_set.poses.copy(), self.particle_set.weights()

    def last_scan_world(self) -> np.ndarray:
        """End points (m, 2) of the last integrated scan in the map frame (best particle)."""
        return self._last_scan_world.copy()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, object]:
        """The whole filter state: numpy arrays and JSON-ready values, no code.

        The configuration, the laser and the seed, the random generator's state, the particles
        (poses, log-weights, trajectory tree), every particle's map, the per-scan trajectory
        records, the sensor intake (timestamp guard, front-end) and the counters. A fresh engine
        built from the same configuration, laser and seed continues bit for bit after
        :meth:`load_state_dict`.
        """
        self._land(wait=True)
        state: dict[str, object] = {
            "config": None if self.config is None else self.config.to_dict(),
            "laser": None if self.laser is None else self.laser.to_dict(),
            "seed": self.seed,
            "rng": self.rng.bit_generator.state,
            "step": self.step,
            "n_scans": self.n_scans,
            "n_resamples": self.n_resamples,
            "update_time": self._update_time,
            "best": self._best,
            "lineage_version": self._lineage_version,
            "records.t": np.asarray(self._records_t, dtype=np.float64),
            "records.step": np.asarray(self._records_step, dtype=np.int64),
            "records.offset": np.asarray(self._records_offset, dtype=np.float64).reshape(-1, 3),
            "engine.odom_correction": self._odom_correction,
            "engine.update_odom": self._update_odom,
            "engine.travel": self._travel,
            "engine.pose": self._pose,
            "engine.last_scan_world": self._last_scan_world,
            "engine.last_odom": self._last_odom,
        }
        state.update(prefixed("particles", self.particle_set.state_dict()))
        state.update(prefixed("maps", self.maps.state_dict()))
        state.update(prefixed("intake", self.intake.state_dict()))
        if self.loop_closing is not None:
            correction = self.loop_closing.wait()  # nothing in flight is lost
            if correction is not None:
                self._apply_correction(correction)
            state.update(prefixed("loop_closing", self.loop_closing.state_dict()))
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Continue from :meth:`state_dict` (of an engine with the same parts)."""
        self._land(wait=True)
        self.rng.bit_generator.state = state["rng"]
        self.particle_set = ParticleSet.from_state_dict(section(state, "particles"))
        self.maps = TiledMapSet.from_state_dict(section(state, "maps"))
        self.intake.load_state_dict(section(state, "intake"))
        if self.loop_closing is not None:
            self.loop_closing.load_state_dict(section(state, "loop_closing"))
        self._records_t = [float(v) for v in state["records.t"]]
        self._records_step = [int(v) for v in state["records.step"]]
        self._records_offset = [tuple(float(v) for v in row) for row in state["records.offset"]]
        self._odom_correction = np.array(state["engine.odom_correction"], dtype=np.float64)
        self._update_odom = np.array(state["engine.update_odom"], dtype=np.float64)
        self._travel = np.array(state["engine.travel"], dtype=np.float64)
        self._pose = np.array(state["engine.pose"], dtype=np.float64)
        self._last_scan_world = np.array(state["engine.last_scan_world"], dtype=np.float64)
        last_odom = state.get("engine.last_odom")
        self._last_odom = None if last_odom is None else np.array(last_odom, dtype=np.float64)
        self.step = int(state["step"])
        self.n_scans = int(state["n_scans"])
        self.n_resamples = int(state["n_resamples"])
        self._update_time = float(state["update_time"])
        self._best = int(state["best"])
        self._lineage_version = int(state["lineage_version"])
        self._grid_cache = None

    def save_checkpoint(self, path: str | Path) -> None:
        """Write :meth:`state_dict` to one ``.npz`` file (:mod:`slamcore.engine.checkpoint`);
        :func:`slamcore.engine.build.load_engine` resumes it."""
        save_state(path, ENGINE_CHECKPOINT, self.state_dict())
