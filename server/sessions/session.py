"""One robot session: an engine, its bounded queue, its worker thread, and what it publishes.

The worker thread owns the engine: it processes queued messages in arrival order and, at the
stream rates, publishes immutable snapshots (pose, map, scene) that any thread may read. Nothing
a viewer does reaches the engine, so a slow viewer cannot slow the filter.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.errors import BadInput, Conflict, Unavailable, Unprocessable
from server.sessions import engine_io
from server.sessions.engine_io import Engine, MapSnapshot, Scene, SensorMessage
from server.sessions.ingest_queue import CALL, IMU, ODOMETRY, SCAN, IngestQueue, Item, QueueClosed
from server.sessions.publisher import Publisher, Rates
from server.sessions.rate_limit import RateLimits, buckets_for
from slamcore.grid import OccupancyGrid
from slamcore.laser_model import LaserModelMonitor
from slamcore.types import (
    ImuSample,
    LaserScan,
    LaserSpec,
    Odometry,
    PoseEstimate,
    SensorDataError,
    TimestampGuard,
)

log = logging.getLogger("slam.server")

LATENCY_WINDOW = 2048
MEMORY_CHECK_EVERY = 20
"""Scans between two looks at the engine's memory against the session's cap."""
LASER_CHECK_EVERY = 50
"""Scans between two looks at the laser-model histogram for an undeclared no-return code."""
CLOCK_JUMP_CONFIRM_S = 1.0
"""Wall time (s) for which stamps refused as too far ahead must tick like a clock before the
session takes them as a real jump of the robot's clock (an NTP step) and follows it."""
CLOCK_JUMP_TOLERANCE_S = 0.5
"""How far (s) such stamps may stray from the wall clock and still count as ticking with it."""

# Per sensor message type: its queue kind (also its timestamp guard sensor and metrics label)
# and the counter of received messages.
QUEUE_KINDS: dict[type, tuple[str, str]] = {
    Odometry: (ODOMETRY, "odometry_received"),
    ImuSample: (IMU, "imu_received"),
    LaserScan: (SCAN, "scans_received"),
}


RATE_LIMITED = {
    SCAN: "scans_rate_limited",
    ODOMETRY: "odometry_rate_limited",
    IMU: "imu_rate_limited",
}
"""Per queue kind: the counter of its messages dropped over the session's rate limit."""


@dataclass(frozen=True, slots=True)
class SessionView:
    """Thread-safe snapshot of a session for viewers (the 3-D view reads this).

    ``trajectory`` (n, 4) t x y theta; ``particle_poses`` (N, 3); ``particle_weights`` (N,);
    ``scan_world`` (m, 2) end points of the last scan in the map frame. Arrays are copies.
    """

    id: str
    robot_id: str
    mode: str
    status: str
    map_version: int
    grid: OccupancyGrid | None
    estimate: PoseEstimate | None
    trajectory: np.ndarray
    particle_poses: np.ndarray
    particle_weights: np.ndarray
    scan_world: np.ndarray


class Session:
    """One robot's live engine; read API: :class:`server.sessions.manager.SessionManager`."""

    def __init__(
        self,
        session_id: str,
        robot_id: str,
        mode: str,
        engine: Engine,
        laser: LaserSpec | None,
        config_overrides: dict[str, Any],
        queue_size: int,
        rates: Rates,
        metrics: Any = None,
        checkpoint: Callable[[Session], None] | None = None,
        job_id: str | None = None,
        created_at: float | None = None,
        seed: int = 0,
        memory_cap_mb: float | None = None,
        max_time_jump_s: float | None = None,
        owner: str | None = None,
        rate_limits: RateLimits | None = None,
        defer_updates: bool = False,
        background_updates: bool = False,
        update_nice: int = 0,
    ) -> None:
        self.id = session_id
        self.robot_id = robot_id
        self.mode = mode
        self.engine = engine
        self.laser = laser
        self.config_overrides = config_overrides
        self.seed = seed
        self.job_id = job_id
        self.owner = owner
        """The robot token whose quota this session counts against (None: an operator's)."""
        self._last_input = time.monotonic()
        self.map_id: str | None = None  # the saved map a localization session runs on
        self.created_at = created_at or time.time()
        self.rates = rates
        self.queue = IngestQueue(queue_size)
        self.status = "running"
        self.last_error: str | None = None
        self.checkpoint_at: float | None = None
        self.warnings: dict[str, str] = {}
        """What is wrong with the input but not fatal, by topic (``laser_model``)."""
        self._laser_monitor: LaserModelMonitor | None = None
        self.memory_cap_mb = memory_cap_mb
        """Engine map memory (MiB) at which the session sheds particles (None = no cap)."""
        self._metrics = metrics
        self._checkpoint = checkpoint
        self._guard = TimestampGuard()
        self.max_time_jump_s = max_time_jump_s
        """How far (s) a stamp may run ahead of the newest, beyond the wall time (None = any)."""
        self._newest_stamp: float | None = None
        self._newest_wall = 0.0
        self._jump_candidate: tuple[float, float] | None = None
        """(stamp, wall time) of the first of the far-ahead stamps refused since the newest."""
        self._lock = threading.Lock()
        self.defer_updates = defer_updates
        """Answer a scan that triggers a filter update with its tracked pose, then update."""
        self._pending_update: Callable[[], PoseEstimate] | None = None
        self.background_updates = defer_updates and engine_io.run_updates_in_background(
            engine, background_updates, update_nice
        )
        """The deferred updates run in the engine's own thread, beside the next scans."""
        self._buckets = buckets_for(rate_limits)
        """Token bucket per rate-limited sensor kind (none for replay jobs)."""
        self._counts = dict.fromkeys(
            ("scans_received", "scans_processed", "scans_dropped", "scans_rejected",
             "odometry_received", "imu_received", "engine_errors", "odometry_jumps",
             *RATE_LIMITED.values()), 0,
        )  # fmt: skip
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._processed_times: deque[float] = deque(maxlen=256)
        self._estimate: PoseEstimate | None = None
        self._estimate_latency: float | None = None
        self.pose_seq = 0
        self.last_scan: LaserScan | None = None  # the newest processed scan (live viewers)
        self.map_version = 0
        self.publisher = Publisher(rates)
        self._last_checkpoint = time.monotonic()
        self._processed_since_checkpoint = 0
        self._thread = threading.Thread(target=self._run, name=f"session-{session_id}", daemon=True)

    # --- lifecycle ----------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop taking input, let the current message finish, fail what was still queued."""
        self.status = "stopped"
        for item in self.queue.close():
            if item.future is not None and not item.future.done():
                item.future.set_exception(QueueClosed("session stopped"))
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def idle_s(self) -> float:
        """Seconds since the last sensor message was queued (or since the session started)."""
        return time.monotonic() - self._last_input

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() and not self.queue.closed

    # --- ingest (any thread; cheap checks, then enqueue) -------------------------------

    def admit(self, kind: str, count: int = 1) -> int:
        """How many of ``count`` messages of ``kind`` the rate limit lets in (the first ones).

        Call it before parsing a message into arrays: the rest are dropped and counted here
        (``scans_rate_limited``, ...). A kind without a limit (or a replay job) takes all.
        """
        bucket = self._buckets.get(kind)
        if bucket is None:
            return count
        with self._lock:
            admitted = bucket.take(count)
            if admitted < count:
                self._counts[RATE_LIMITED[kind]] += count - admitted
        if admitted < count and self._metrics is not None:
            self._metrics.rate_limited.labels(kind).inc(count - admitted)
        return admitted

    def submit(self, message: SensorMessage, block: bool = False) -> Future | None:
        """Check and queue odometry, an IMU sample or a scan; a scan's future gets its pose.

        Raises :class:`BadInput` for a scan that does not fit the session's laser,
        :class:`Conflict` for a timestamp going backwards, :class:`Unprocessable` for one too
        far ahead (``max_time_jump_s``), :class:`Unavailable` when stopping.
        """
        return self.submit_many([message], block)[0]

    def submit_many(
        self, messages: list[SensorMessage], block: bool = False
    ) -> list[Future | None]:
        """Check every message, then queue them all: a batch is taken whole or not at all.

        Raises what :meth:`submit` raises, for the first message refused; nothing is queued then.
        """
        with self._lock:
            saved = (self._guard.state_dict(), self._newest_stamp, self._newest_wall, self.laser)
            try:
                for message in messages:
                    self._check(message)
            except Exception:
                guard, self._newest_stamp, self._newest_wall, self.laser = saved
                self._guard.load_state_dict(guard)
                raise
        futures = []
        for message in messages:
            kind, counter = QUEUE_KINDS[type(message)]
            futures.append(self._enqueue(Item(kind, message), counter, block))
        return futures

    def submit_scan(self, fields: dict[str, Any], block: bool = False) -> Future:
        """Build a scan from ingest fields (geometry defaults to the session's laser), queue it."""
        return self.submit(self._build_scan(fields), block)

    def submit_scans(self, batch: list[dict[str, Any]]) -> list[Future]:
        """Build scans from ingest fields and queue them, all or none."""
        return self.submit_many([self._build_scan(fields) for fields in batch])

    def call(self, function: Callable[[Engine], Any]) -> Future:
        """Run ``function(engine)`` in the worker thread, in order with the queued messages."""
        return self._enqueue(Item(CALL, function), None, False)

    def _build_scan(self, fields: dict[str, Any]) -> LaserScan:
        laser = self.laser
        try:
            with np.errstate(over="ignore"):  # beyond float32 is inf: "no return"
                ranges = np.asarray(fields["ranges"], dtype=np.float32)
        except (TypeError, ValueError):
            raise BadInput("ranges must be numbers or null", "ranges") from None
        if laser is None and (
            fields.get("angle_min") is None or fields.get("angle_increment") is None
        ):
            raise BadInput(
                "this session has no laser description: send angle_min and angle_increment "
                "with the scan, or create the session with a laser",
                "angle_min",
            )

        def pick(name: str, default: float) -> float:
            value = fields.get(name)
            return default if value is None else float(value)

        try:
            return LaserScan.create(
                timestamp=fields["timestamp"],
                ranges=ranges,
                angle_min=pick("angle_min", laser.angle_min if laser else 0.0),
                angle_increment=pick("angle_increment", laser.angle_increment if laser else 0.0),
                range_min=pick("range_min", laser.range_min if laser else 0.0),
                range_max=pick("range_max", laser.range_max if laser else 30.0),
                intensities=fields.get("intensities"),
            )
        except SensorDataError as exc:
            self._reject(SCAN)
            raise BadInput(exc.message, exc.field) from None

    def _check(self, message: SensorMessage) -> None:
        """Laser fit (scans), then time checks; the caller holds ``self._lock``."""
        kind = QUEUE_KINDS[type(message)][0]
        if kind == SCAN:
            self._check_laser(message)
        self._check_time(kind, message.timestamp)

    def _check_laser(self, scan: LaserScan) -> None:
        """The first scan of a session without a laser sets it; every scan must then fit it."""
        try:
            if self.laser is None:
                self.laser = LaserSpec(
                    scan.n_beams, scan.angle_min, scan.angle_increment,
                    scan.range_min, scan.range_max,
                )  # fmt: skip
            self.laser.check(scan)
        except SensorDataError as exc:
            self._reject(SCAN)
            raise BadInput(exc.message, exc.field) from None

    def _check_time(self, sensor: str, timestamp: float) -> None:
        """Refuse a stamp going backwards for its sensor, or running far ahead of the session.

        A robot's clock cannot run ahead of the wall clock: a stamp may lead the session's
        newest accepted stamp by ``max_time_jump_s`` plus the wall time since that stamp came,
        so a paused robot resumes freely while one stamp from the far future (which would make
        every later real stamp "go backwards") is refused. Far-ahead stamps that keep ticking
        with the wall clock for :data:`CLOCK_JUMP_CONFIRM_S` are a real clock step: followed.
        The first stamp has no reference.
        """
        now = time.monotonic()
        newest, bound = self._newest_stamp, self.max_time_jump_s
        if bound is not None and newest is not None:
            ahead = timestamp - newest
            too_far = ahead > bound + (now - self._newest_wall)
            if too_far and not self._clock_stepped(timestamp, now):
                self._reject(sensor)
                raise Unprocessable(
                    f"{sensor} timestamp {timestamp!r} is {ahead:.3g} s ahead of the session's "
                    f"newest ({newest:.6f}), more than max_time_jump_s ({bound:g} s) plus the "
                    "time since",
                    "timestamp",
                )
        try:
            self._guard.check(sensor, timestamp)
        except SensorDataError as exc:
            self._reject(sensor)
            raise Conflict(exc.message, "timestamp") from None
        if newest is None or timestamp > newest:
            self._newest_stamp, self._newest_wall = timestamp, now
        self._jump_candidate = None

    def _clock_stepped(self, timestamp: float, now: float) -> bool:
        """Whether refused far-ahead stamps have ticked like a clock long enough to follow."""
        if self._jump_candidate is not None:
            stamp, wall = self._jump_candidate
            waited = now - wall
            if abs((timestamp - stamp) - waited) <= max(CLOCK_JUMP_TOLERANCE_S, 0.5 * waited):
                return waited >= CLOCK_JUMP_CONFIRM_S
        self._jump_candidate = (timestamp, now)
        return False

    def _reject(self, kind: str) -> None:
        if kind == SCAN:
            self._counts["scans_rejected"] += 1
        if self._metrics is not None:
            self._metrics.rejected.labels(kind).inc()

    def _enqueue(self, item: Item, counter: str | None, block: bool) -> Future | None:
        # Only scans and calls have an answer; odometry and IMU need no future (and its lock).
        item.future = Future() if item.kind in (SCAN, CALL) else None
        try:
            dropped = self.queue.put(item, block=block, timeout=None if block else 0)
        except QueueClosed:
            raise Unavailable("session is stopping") from None
        with self._lock:
            if counter is not None:
                self._counts[counter] += 1
                self._last_input = item.received
            for old in dropped:
                if old.kind == SCAN:
                    self._counts["scans_dropped"] += 1
        if self._metrics is not None:
            if counter is not None:
                self._metrics.messages.labels(item.kind).inc()
            scans_dropped = sum(1 for old in dropped if old.kind == SCAN)
            if scans_dropped:
                self._metrics.dropped.inc(scans_dropped)
        for old in dropped:
            if old.future is not None and not old.future.done():
                old.future.set_result(None)
        return item.future

    # --- worker thread ------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            item = self.queue.get(timeout=0.25)
            if item is None:
                if self.queue.closed:
                    return
                self._after_message()
                continue
            try:
                result = self._process(item)
            except Exception as exc:  # one bad message must never kill the session
                with self._lock:
                    self._counts["engine_errors"] += 1
                    self.last_error = f"{item.kind}: {exc}"
                if self._metrics is not None:
                    self._metrics.engine_errors.inc()
                if item.kind != CALL:
                    log.warning("session %s: %s raised %r", self.id, item.kind, exc)
                if item.future is not None and not item.future.done():
                    item.future.set_exception(exc)
                self._finish_update()  # the engine must not take anything before it
                continue
            if item.future is not None and not item.future.done():
                item.future.set_result(result)  # the reply goes out before a pending update
            if item.kind == SCAN:
                self._finish_update()
                self._after_message()

    def _finish_update(self) -> None:
        """Run the filter update the last scan left pending, before the next message.

        The scan was answered with its tracked pose; the next scans queue meanwhile and are
        processed after the update, in order. The session's estimate becomes the update's.
        """
        finish, self._pending_update = self._pending_update, None
        if finish is None:
            return
        started = time.perf_counter()
        try:
            estimate = finish()
            self._watch_memory()
        except Exception as exc:  # as in _run: a failing update must not kill the session
            with self._lock:
                self._counts["engine_errors"] += 1
                self.last_error = f"filter update: {exc}"
            if self._metrics is not None:
                self._metrics.engine_errors.inc()
            log.warning("session %s: the filter update raised %r", self.id, exc)
            return
        map_version = engine_io.map_version(self.engine)
        with self._lock:
            self.map_version = map_version
            self._estimate = estimate
        if self._metrics is not None:
            self._metrics.engine_time.observe(time.perf_counter() - started)

    def _after_message(self) -> None:
        """Publish snapshots and checkpoint when due; a failure here must not stop the worker."""
        try:
            self.publisher.publish(self.engine, self.pose_seq)
            self._maybe_checkpoint()
        except Exception as exc:
            with self._lock:
                self._counts["engine_errors"] += 1
                self.last_error = f"publish: {exc}"
            log.warning("session %s: publishing failed: %r", self.id, exc)

    def _process(self, item: Item) -> Any:
        if item.kind == CALL:
            return item.payload(self.engine)
        started = time.perf_counter()
        if self.defer_updates and item.kind == SCAN:
            estimate, self._pending_update = engine_io.feed_deferred(self.engine, item.payload)
        else:
            estimate = engine_io.feed(self.engine, item.payload)
        if estimate is None:
            return None  # odometry and IMU produce no pose
        self._watch_laser(item.payload)
        self._watch_memory()
        self._watch_odometry_jump(estimate)
        self._watch_localization(estimate)
        engine_s = time.perf_counter() - started
        now = time.monotonic()
        latency = now - item.received
        map_version = engine_io.map_version(self.engine)
        with self._lock:
            self.map_version = map_version
            self._estimate = estimate
            self._estimate_latency = latency
            self.last_scan = item.payload
            self.pose_seq += 1
            self._counts["scans_processed"] += 1
            self._latencies.append(latency)
            self._processed_times.append(now)
            self._processed_since_checkpoint += 1
        if self._metrics is not None:
            self._metrics.scan_latency.observe(latency)
            self._metrics.engine_time.observe(engine_s)
        return estimate, latency

    def _watch_laser(self, scan: LaserScan) -> None:
        """Warn when the scans disagree with the declared laser (an undeclared no-return code)."""
        if self._laser_monitor is None:
            self._laser_monitor = LaserModelMonitor(scan.range_max)
        monitor = self._laser_monitor
        monitor.observe(scan.ranges)
        if "laser_model" in self.warnings or monitor.scans % LASER_CHECK_EVERY:
            return
        message = monitor.warning()
        if message is not None:
            self.warnings["laser_model"] = message
            log.warning("session %s: %s", self.id, message)

    def _watch_odometry_jump(self, estimate: PoseEstimate) -> None:
        """Count an odometry step the engine took as no motion (too long to be driven)."""
        jump = estimate.diagnostics.get("odometry_jump")
        if not isinstance(jump, dict):
            return
        message = (
            f"odometry: a jump of {jump['translation']:.2f} m, {jump['rotation']:.2f} rad was "
            "ignored (taken as no motion)"
        )
        with self._lock:
            self._counts["odometry_jumps"] += 1
            self.last_error = message
        if self._metrics is not None:
            self._metrics.odometry_jumps.inc()
        log.warning("session %s: %s", self.id, message)

    def _watch_localization(self, estimate: PoseEstimate) -> None:
        """Warn while a localizer's score has stayed below its ``score_alarm`` for
        ``score_alarm_s``; the warning goes when the score is back."""
        alarm = estimate.diagnostics.get("localization_alarm")
        if alarm is None:
            return
        if not alarm:  # the score is back (a low stretch raises the alarm once, for good)
            self.warnings.pop("localization", None)
            return
        if "localization" not in self.warnings:
            score = float(estimate.diagnostics.get("localization_score", 0.0))
            message = (
                f"localization: the localization score ({score:.2f}) has stayed below the "
                "alarm threshold (localization.score_alarm for localization.score_alarm_s)"
            )
            self.warnings["localization"] = message
            log.warning("session %s: %s", self.id, message)

    def _watch_memory(self) -> None:
        """At the memory cap, halve the particles (down to one) and say so in the status."""
        cap = self.memory_cap_mb
        if cap is None or self._counts["scans_processed"] % MEMORY_CHECK_EVERY:
            return
        used = engine_io.memory_bytes(self.engine) / 2**20
        if used <= cap:
            return
        before, after = engine_io.shed_particles(self.engine)
        if after == before:
            message = f"map memory {used:.1f} MiB is over the cap of {cap:.1f} MiB (1 particle)"
        else:
            message = (
                f"map memory {used:.1f} MiB reached the cap of {cap:.1f} MiB: particles "
                f"reduced from {before} to {after}"
            )
        if self.warnings.get("memory") != message:
            self.warnings["memory"] = message
            log.warning("session %s: %s", self.id, message)

    def _maybe_checkpoint(self) -> None:
        interval = self.rates.checkpoint_interval_s
        if self._checkpoint is None or interval <= 0 or self._processed_since_checkpoint == 0:
            return
        if time.monotonic() - self._last_checkpoint < interval:
            return
        self.checkpoint_now()

    def checkpoint_now(self) -> None:
        """Write a checkpoint (worker thread only, or via :meth:`call`)."""
        if self._checkpoint is None:
            return
        self._last_checkpoint = time.monotonic()
        self._processed_since_checkpoint = 0
        try:
            self._checkpoint(self)
            self.checkpoint_at = time.time()
        except Exception as exc:
            self.last_error = f"checkpoint: {exc}"
            log.warning("session %s: checkpoint failed: %r", self.id, exc)

    # --- read side (any thread) ---------------------------------------------------------

    def watch(self, delta: int) -> None:
        self.publisher.watch(delta)

    @property
    def estimate(self) -> PoseEstimate | None:
        return self._estimate

    def pose_dict(self) -> dict[str, Any] | None:
        with self._lock:
            estimate, latency = self._estimate, self._estimate_latency
        return None if estimate is None else engine_io.pose_to_dict(estimate, latency)

    def map_snapshot(self) -> MapSnapshot | None:
        return self.publisher.map_snapshot()

    def tiles_since(self, seq: int) -> np.ndarray | None:
        return self.publisher.tiles_since(seq)

    def scene(self) -> Scene | None:
        return self.publisher.scene()

    def cache_message(self, key: tuple, text: str) -> None:
        self.publisher.cache_message(key, text)

    @property
    def message_cache(self) -> dict[tuple, str]:
        return self.publisher.message_cache

    @property
    def scans_processed(self) -> int:
        return self._counts["scans_processed"]

    def stats(self) -> dict[str, Any]:
        with self._lock:
            counts = dict(self._counts)
            latencies = np.fromiter(self._latencies, dtype=np.float64)
            times = list(self._processed_times)
        counts["queue_depth"] = self.queue.depth
        counts["processing_lag_s"] = self.queue.oldest_age()
        if latencies.size:
            counts["latency_p50_s"] = float(np.percentile(latencies, 50))
            counts["latency_p99_s"] = float(np.percentile(latencies, 99))
        recent = [t for t in times if time.monotonic() - t < 5.0]
        counts["scans_per_s"] = len(recent) / 5.0 if recent else 0.0
        return counts

    def public(self) -> dict[str, Any]:
        """The body of ``GET /sessions/{id}`` and of stream ``status`` messages."""
        pose = self.pose_dict()
        return {
            "id": self.id,
            "robot_id": self.robot_id,
            "mode": self.mode,
            "status": self.status,
            "created_at": self.created_at,
            "job_id": self.job_id,
            "laser": self.laser.to_dict() if self.laser else None,
            "stats": self.stats(),
            "n_effective": pose["n_effective"] if pose else None,
            "pose": pose,
            "sensor_weights": pose["sensor_weights"] if pose else {},
            "map_version": self.map_version,
            "map_id": self.map_id,
            "last_error": self.last_error,
            "checkpoint_at": self.checkpoint_at,
            "warnings": dict(self.warnings),
            "node": getattr(self.engine, "node_id", None),  # a Ray node (backend ray)
        }

    def view(self) -> SessionView:
        """Snapshot for the 3-D view; marks the session as watched for a few seconds."""
        grid = self.publisher.grid()
        snapshot, scene = self.publisher.map_snapshot(), self.publisher.scene()
        empty2 = np.zeros((0, 2))
        return SessionView(
            id=self.id,
            robot_id=self.robot_id,
            mode=self.mode,
            status=self.status,
            map_version=snapshot.version if snapshot else 0,
            grid=grid,
            estimate=self._estimate,
            trajectory=scene.trajectory if scene else np.zeros((0, 4)),
            particle_poses=scene.particle_poses if scene else np.zeros((0, 3)),
            particle_weights=scene.particle_weights if scene else np.zeros(0),
            scan_world=scene.scan_world if scene else empty2,
        )
