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

from server import engine_io
from server.engine_io import MapSnapshot, Scene
from server.errors import BadInput, Conflict, Unavailable
from server.ingest_queue import CALL, IMU, ODOMETRY, SCAN, IngestQueue, Item, QueueClosed
from server.tiles import changed_tiles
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

TILE_HISTORY = 32
LATENCY_WINDOW = 2048
VIEW_INTEREST_S = 5.0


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
    grid: Any
    estimate: PoseEstimate | None
    trajectory: np.ndarray
    particle_poses: np.ndarray
    particle_weights: np.ndarray
    scan_world: np.ndarray


@dataclass(frozen=True, slots=True)
class Rates:
    map_hz: float = 2.0
    scene_hz: float = 5.0
    max_particles: int = 300
    max_trajectory: int = 5000
    checkpoint_interval_s: float = 0.0


class Session:
    """A live engine for one robot. See :class:`server.manager.SessionManager` for the read API."""

    def __init__(
        self,
        session_id: str,
        robot_id: str,
        mode: str,
        engine: Any,
        laser: LaserSpec | None,
        config_overrides: dict[str, Any],
        queue_size: int,
        rates: Rates,
        metrics: Any = None,
        checkpoint: Callable[[Session], None] | None = None,
        job_id: str | None = None,
        created_at: float | None = None,
        seed: int = 0,
    ) -> None:
        self.id = session_id
        self.robot_id = robot_id
        self.mode = mode
        self.engine = engine
        self.laser = laser
        self.config_overrides = config_overrides
        self.seed = seed
        self.job_id = job_id
        self.created_at = created_at or time.time()
        self.rates = rates
        self.queue = IngestQueue(queue_size)
        self.status = "running"
        self.last_error: str | None = None
        self.checkpoint_at: float | None = None
        self._metrics = metrics
        self._checkpoint = checkpoint
        self._guard = TimestampGuard()
        self._lock = threading.Lock()
        self._counts = dict.fromkeys(
            ("scans_received", "scans_processed", "scans_dropped", "scans_rejected",
             "odometry_received", "imu_received", "engine_errors"), 0,
        )  # fmt: skip
        self._latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._processed_times: deque[float] = deque(maxlen=256)
        self._estimate: PoseEstimate | None = None
        self._estimate_latency: float | None = None
        self.pose_seq = 0
        self.map_version = 0
        self._map: MapSnapshot | None = None
        self._map_seq = 0
        self._tile_history: deque[tuple[int, tuple, np.ndarray | None]] = deque(maxlen=TILE_HISTORY)
        self._scene: Scene | None = None
        self._scene_seq = 0
        self._last_map_publish = 0.0
        self._last_scene_publish = 0.0
        self._last_checkpoint = time.monotonic()
        self._processed_since_checkpoint = 0
        self.watchers = 0
        self._view_interest = 0.0
        self._view_cache: tuple[int, Any] | None = None
        self.message_cache: dict[tuple, str] = {}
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

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() and not self.queue.closed

    # --- ingest (any thread; cheap checks, then enqueue) -------------------------------

    def submit_odometry(self, odom: Odometry, block: bool = False) -> Future:
        self._check_time(ODOMETRY, odom.timestamp)
        return self._enqueue(Item(ODOMETRY, odom), "odometry_received", block)

    def submit_imu(self, imu: ImuSample, block: bool = False) -> Future:
        self._check_time(IMU, imu.timestamp)
        return self._enqueue(Item(IMU, imu), "imu_received", block)

    def submit_scan(self, fields: dict[str, Any], block: bool = False) -> Future:
        """Validate a scan against the session's laser and queue it; the future gets the pose."""
        scan = self._build_scan(fields)
        self._check_time(SCAN, scan.timestamp)
        return self._enqueue(Item(SCAN, scan), "scans_received", block)

    def call(self, function: Callable[[Any], Any]) -> Future:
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
            scan = LaserScan.create(
                timestamp=fields["timestamp"],
                ranges=ranges,
                angle_min=pick("angle_min", laser.angle_min if laser else 0.0),
                angle_increment=pick("angle_increment", laser.angle_increment if laser else 0.0),
                range_min=pick("range_min", laser.range_min if laser else 0.0),
                range_max=pick("range_max", laser.range_max if laser else 30.0),
                intensities=fields.get("intensities"),
            )
            with self._lock:
                if self.laser is None:
                    self.laser = LaserSpec(
                        scan.n_beams, scan.angle_min, scan.angle_increment,
                        scan.range_min, scan.range_max,
                    )  # fmt: skip
                self.laser.check(scan)
        except SensorDataError as exc:
            self._reject(SCAN)
            raise BadInput(exc.message, exc.field) from None
        return scan

    def _check_time(self, sensor: str, timestamp: float) -> None:
        with self._lock:
            try:
                self._guard.check(sensor, timestamp)
            except SensorDataError as exc:
                self._reject(sensor)
                raise Conflict(exc.message, "timestamp") from None

    def _reject(self, kind: str) -> None:
        if kind == SCAN:
            self._counts["scans_rejected"] += 1
        if self._metrics is not None:
            self._metrics.rejected.labels(kind).inc()

    def _enqueue(self, item: Item, counter: str | None, block: bool) -> Future:
        item.future = Future()
        try:
            dropped = self.queue.put(item, block=block, timeout=None if block else 0)
        except QueueClosed:
            raise Unavailable("session is stopping") from None
        with self._lock:
            if counter is not None:
                self._counts[counter] += 1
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
                self._publish(force_map=False)
                self._maybe_checkpoint()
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
                continue
            if item.future is not None and not item.future.done():
                item.future.set_result(result)
            if item.kind == SCAN:
                self._publish(force_map=False)
                self._maybe_checkpoint()

    def _process(self, item: Item) -> Any:
        if item.kind == ODOMETRY:
            self.engine.add_odometry(item.payload)
            return None
        if item.kind == IMU:
            self.engine.add_imu(item.payload)
            return None
        if item.kind == CALL:
            return item.payload(self.engine)
        started = time.perf_counter()
        estimate = self.engine.add_scan(item.payload)
        engine_s = time.perf_counter() - started
        now = time.monotonic()
        latency = now - item.received
        map_version = int(self.engine.map_version)
        with self._lock:
            self.map_version = map_version
            self._estimate = estimate
            self._estimate_latency = latency
            self.pose_seq += 1
            self._counts["scans_processed"] += 1
            self._latencies.append(latency)
            self._processed_times.append(now)
            self._processed_since_checkpoint += 1
        if self._metrics is not None:
            self._metrics.scan_latency.observe(latency)
            self._metrics.engine_time.observe(engine_s)
        return estimate, latency

    def _interested(self) -> bool:
        return self.watchers > 0 or time.monotonic() - self._view_interest < VIEW_INTEREST_S

    def _publish(self, force_map: bool) -> None:
        now = time.monotonic()
        if not (self._interested() or force_map):
            return
        if force_map or now - self._last_map_publish >= 1.0 / self.rates.map_hz:
            self._last_map_publish = now
            if self._map is None or self.engine.map_version != self._map.version:
                self._publish_map()
        if now - self._last_scene_publish >= 1.0 / self.rates.scene_hz:
            self._last_scene_publish = now
            if self._scene is None or self._scene_seq != self.pose_seq:
                self._scene_seq = self.pose_seq
                scene = engine_io.export_scene(
                    self.engine, self.pose_seq, self.rates.max_particles, self.rates.max_trajectory
                )
                self._scene = scene

    def _publish_map(self) -> None:
        previous = self._map
        snapshot = engine_io.export_map(self.engine, self._map_seq + 1)
        if snapshot.cells.size == 0:
            return  # nothing mapped yet
        mask = None
        if previous is not None and previous.geometry == snapshot.geometry:
            mask = changed_tiles(previous.cells, snapshot.cells, snapshot.tile_size)
        with self._lock:
            self._map_seq = snapshot.seq
            self._tile_history.append((snapshot.seq, snapshot.geometry, mask))
            self._map = snapshot
            if len(self.message_cache) > 16:
                self.message_cache.clear()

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
        with self._lock:
            self.watchers = max(0, self.watchers + delta)

    @property
    def estimate(self) -> PoseEstimate | None:
        return self._estimate

    def pose_dict(self) -> dict[str, Any] | None:
        with self._lock:
            estimate, latency = self._estimate, self._estimate_latency
        return None if estimate is None else engine_io.pose_to_dict(estimate, latency)

    def map_snapshot(self) -> MapSnapshot | None:
        self._view_interest = time.monotonic()
        return self._map

    def tiles_since(self, seq: int) -> np.ndarray | None:
        """Union of changed-tile masks after ``seq`` up to the newest map; None = send full."""
        with self._lock:
            history = list(self._tile_history)
            current = self._map
        if current is None:
            return None
        newer = [entry for entry in history if entry[0] > seq]
        if not newer or newer[0][0] != seq + 1:
            return None
        union = None
        for _, geometry, mask in newer:
            if mask is None or geometry != current.geometry:
                return None
            union = mask.copy() if union is None else union | mask
        return union

    def scene(self) -> Scene | None:
        self._view_interest = time.monotonic()
        return self._scene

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
            "laser": engine_io.laser_to_dict(self.laser) if self.laser else None,
            "stats": self.stats(),
            "n_effective": pose["n_effective"] if pose else None,
            "pose": pose,
            "sensor_weights": pose["sensor_weights"] if pose else {},
            "map_version": self.map_version,
            "last_error": self.last_error,
            "checkpoint_at": self.checkpoint_at,
        }

    def view(self) -> SessionView:
        """Snapshot for the 3-D view; marks the session as watched for a few seconds."""
        self._view_interest = time.monotonic()
        snapshot, scene = self._map, self._scene
        grid = None
        if snapshot is not None:
            cached = self._view_cache
            if cached is not None and cached[0] == snapshot.seq:
                grid = cached[1]
            else:
                from slamcore.grid import OccupancyGrid

                grid = OccupancyGrid.from_ros(snapshot.cells, snapshot.resolution, snapshot.origin)
                self._view_cache = (snapshot.seq, grid)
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
