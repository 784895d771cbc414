"""What a session publishes for viewers: immutable map and scene snapshots, and tile history.

The session's worker thread calls :meth:`Publisher.publish` after messages (it owns the engine);
viewers on any thread read the snapshots. Snapshots are only taken while someone watches: a
stream client (``watch``) or a recent reader (the 3-D view, a new stream).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from server.sessions import engine_io
from server.sessions.engine_io import Engine, MapSnapshot, Scene
from server.sessions.tiles import changed_tiles
from slamcore.grid import OccupancyGrid

TILE_HISTORY = 32
VIEW_INTEREST_S = 5.0
MESSAGE_CACHE_SIZE = 16


@dataclass(frozen=True, slots=True)
class Rates:
    """Publication rates (Hz) and sizes; the checkpoint interval (s, 0 = never)."""

    map_hz: float = 2.0
    scene_hz: float = 5.0
    max_particles: int = 300
    max_trajectory: int = 5000
    checkpoint_interval_s: float = 0.0


class Publisher:
    def __init__(self, rates: Rates) -> None:
        self.rates = rates
        self._lock = threading.Lock()
        self._map: MapSnapshot | None = None
        self._map_seq = 0
        self._tile_history: deque[tuple[int, tuple, np.ndarray | None]] = deque(maxlen=TILE_HISTORY)
        self._scene: Scene | None = None
        self._last_map_publish = 0.0
        self._last_scene_publish = 0.0
        self._view_interest = 0.0
        self._grid_cache: tuple[int, OccupancyGrid] | None = None
        self.watchers = 0
        self.message_cache: dict[tuple, str] = {}

    # --- worker thread ------------------------------------------------------------------

    def publish(self, engine: Engine, pose_seq: int) -> None:
        """Take the snapshots that are due (map at ``map_hz`` if changed, scene at ``scene_hz``)."""
        now = time.monotonic()
        if not self.interested():
            return
        if now - self._last_map_publish >= 1.0 / self.rates.map_hz:
            self._last_map_publish = now
            if self._map is None or engine_io.map_version(engine) != self._map.version:
                self._publish_map(engine)
        if now - self._last_scene_publish >= 1.0 / self.rates.scene_hz:
            self._last_scene_publish = now
            if self._scene is None or self._scene.seq != pose_seq:
                rates = self.rates
                self._scene = engine_io.export_scene(
                    engine, pose_seq, rates.max_particles, rates.max_trajectory
                )

    def _publish_map(self, engine: Engine) -> None:
        previous = self._map
        snapshot = engine_io.export_map(engine, self._map_seq + 1)
        if snapshot.cells.size == 0:
            return  # nothing mapped yet
        mask = None
        if previous is not None and previous.geometry == snapshot.geometry:
            mask = changed_tiles(previous.cells, snapshot.cells, snapshot.tile_size)
        with self._lock:
            self._map_seq = snapshot.seq
            self._tile_history.append((snapshot.seq, snapshot.geometry, mask))
            self._map = snapshot

    # --- any thread ---------------------------------------------------------------------

    def interested(self) -> bool:
        return self.watchers > 0 or time.monotonic() - self._view_interest < VIEW_INTEREST_S

    def watch(self, delta: int) -> None:
        with self._lock:
            self.watchers = max(0, self.watchers + delta)

    def map_snapshot(self) -> MapSnapshot | None:
        self._view_interest = time.monotonic()
        return self._map

    def scene(self) -> Scene | None:
        self._view_interest = time.monotonic()
        return self._scene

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

    def cache_message(self, key: tuple, text: str) -> None:
        """Remember an encoded stream message shared by all viewers (bounded)."""
        if len(self.message_cache) >= MESSAGE_CACHE_SIZE:
            self.message_cache.clear()
        self.message_cache[key] = text

    def grid(self) -> OccupancyGrid | None:
        """The newest map as an :class:`OccupancyGrid` (built once per snapshot), or None."""
        snapshot = self.map_snapshot()
        if snapshot is None:
            return None
        cached = self._grid_cache
        if cached is not None and cached[0] == snapshot.seq:
            return cached[1]
        grid = OccupancyGrid.from_ros(snapshot.cells, snapshot.resolution, snapshot.origin)
        self._grid_cache = (snapshot.seq, grid)
        return grid
