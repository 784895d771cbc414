"""The engine's side of loop closure: graph nodes, their scans, optimization, the map rebuild.

A particle filter cannot close a large loop once its particles lost diversity, and a match
that slides along a corridor writes the slide into every map. The pose graph of
:mod:`slamcore.graph` fixes both, as Cartographer and slam_toolbox do: after every filter
update the best particle's pose and scan become a graph node; the loop closer matches the scan
against old submaps, and an optimization with a robust kernel moves every node.

When an optimization is applied (:meth:`slamcore.engine.SlamEngine` does it between two
updates):

1. the loop closer takes the optimized poses; nodes added after its snapshot move rigidly
   with the latest optimized one (transform ``T``);
2. every particle's pose moves by ``T`` (the cloud keeps its spread) and its log-weight is
   reset: all particles now share one history, the optimized node chain;
3. one map is rebuilt from every node's scan at its optimized pose and shared by all particles
   (copy-on-write tiles: one map's memory).

With ``background`` the optimization runs in a worker thread and is applied at the first
update after it finished: the filter never waits. The rebuild stays in the filter's thread
(it writes the maps the filter reads).
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

import slamcore.graph as graph  # its solver and matcher (scipy) load on first use
from slamcore.engine.tilemap import TiledMapSet
from slamcore.geometry import compose, wrap_angles
from slamcore.graph.config import LoopClosureConfig
from slamcore.state import prefixed, section

if TYPE_CHECKING:
    from slamcore.graph import Correction, LoopCloser

__all__ = ["LoopClosing", "ScanInsert"]


@dataclass(frozen=True)
class ScanInsert:
    """A scan as it goes into the maps: ranges (float32, n) after the range limits, and the
    parameters of :meth:`TiledMapSet.insert_scans`."""

    ranges: np.ndarray
    range_min: float
    range_max: float
    max_clear_range: float
    max_free_range: float | None


class LoopClosing:
    """Graph nodes with their scans, optimizations and map rebuilds for one engine.

    Parameters
    ----------
    closer : the pose graph and closure search.
    angles : beam angles of the laser (rad, n).
    background : optimize in a worker thread.
    min_correction, min_correction_angle : an optimization that moves the latest node less
        than this (m, rad) is applied to the graph only; the particles and maps stay.
    """

    def __init__(
        self,
        closer: LoopCloser,
        background: bool = False,
        min_correction: float = 0.02,
        min_correction_angle: float = 0.005,
    ) -> None:
        self.closer = closer
        self.background = bool(background)
        self.min_correction = float(min_correction)
        self.min_correction_angle = float(min_correction_angle)
        self.corrections = 0  # optimizations applied to particles and maps
        self.optimizations = 0
        self._ranges: list[np.ndarray] = []
        self._mounts: list[np.ndarray] = []
        self._inserts: list[tuple[float, float, float, float]] = []
        self._pending: Future | None = None
        self._executor: ThreadPoolExecutor | None = None

    @classmethod
    def create(
        cls,
        config: LoopClosureConfig,
        background: bool = False,
        min_correction: float = 0.02,
        min_correction_angle: float = 0.005,
    ) -> LoopClosing:
        """A loop closer with ``config``, wrapped for the engine."""
        return cls(graph.LoopCloser(config), background, min_correction, min_correction_angle)

    # ------------------------------------------------------------------ the engine's calls
    def add_node(
        self, timestamp: float, pose: np.ndarray, points: np.ndarray, insert: ScanInsert, mount
    ) -> int:
        """Add the update's node (base pose, base-frame points) and keep its scan."""
        node = self.closer.add_node(timestamp, pose, points)
        self._ranges.append(np.asarray(insert.ranges, dtype=np.float32).copy())
        self._mounts.append(np.asarray(mount, dtype=np.float64).copy())
        free = insert.max_free_range or 0.0
        self._inserts.append((insert.range_min, insert.range_max, insert.max_clear_range, free))
        return node

    def ready(self) -> Correction | None:
        """An optimization to apply now, or None; starts one when enough closures came in."""
        pending = self._pending
        if pending is not None:
            if not pending.done():
                return None
            self._pending = None
            return self._counted(pending.result())
        if not self.closer.optimization_due:
            return None
        snapshot = self.closer.snapshot()
        if not self.background:
            return self._counted(graph.optimize_snapshot(snapshot))
        if self._executor is None:
            self._executor = ThreadPoolExecutor(1, thread_name_prefix="pose-graph")
        self._pending = self._executor.submit(graph.optimize_snapshot, snapshot)
        return None

    def significant(self, correction: Correction) -> bool:
        """Whether ``correction`` moves the latest node enough to rebuild the maps."""
        old, new = correction.old_latest_pose, correction.new_latest_pose
        moved = float(np.hypot(new[0] - old[0], new[1] - old[1]))
        turned = abs(float(wrap_angles(np.array([new[2] - old[2]]))[0]))
        return moved >= self.min_correction or turned >= self.min_correction_angle

    def rebuild(self, maps: TiledMapSet, poses: np.ndarray, angles: np.ndarray) -> TiledMapSet:
        """One map from every node's scan at ``poses`` (base, (n_nodes, 3)), shared by all
        particles."""
        fresh = maps.empty_like()
        fresh.version = maps.version
        one = np.zeros(1, dtype=np.int64)
        sensor = np.zeros((fresh.n_particles, 3))
        for node in range(poses.shape[0]):  # one kernel call per node scan
            sensor[0] = compose(poses[node], self._mounts[node])
            range_min, range_max, clear, free = self._inserts[node]
            fresh.insert_scans(
                sensor, self._ranges[node], angles, range_min, range_max, clear,
                particles=one, max_free_range=free or None,
            )  # fmt: skip
        fresh.resample(np.zeros(fresh.n_particles, dtype=np.int64))
        return fresh

    def wait(self) -> Correction | None:
        """Block until a background optimization finished; its correction (or None)."""
        pending, self._pending = self._pending, None
        return None if pending is None else self._counted(pending.result())

    # ------------------------------------------------------------------ views
    def loop_segments(self) -> np.ndarray:
        """``(anchor xy, node xy)`` (k, 2, 2) of each accepted closure, for drawing."""
        return self.closer.loop_segments()

    def diagnostics(self) -> dict[str, object]:
        closer = self.closer
        report = closer.last_search
        return {
            "nodes": closer.n_nodes,
            "submaps": len(closer.submaps),
            "closures": len(closer.closures),
            "optimizations": self.optimizations,
            "corrections": self.corrections,
            "search_s": 0.0 if report is None else report.elapsed_s,
        }

    def memory_bytes(self) -> int:
        """The graph, its submaps and the kept node scans."""
        kept = sum(r.nbytes for r in self._ranges) + 56 * len(self._ranges)
        return int(self.closer.memory_bytes() + kept)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, object]:
        """Graph, submaps, closures and node scans (a pending optimization is finished first
        by the engine, so nothing in flight is lost)."""
        state: dict[str, object] = {
            "corrections": self.corrections,
            "optimizations": self.optimizations,
            "ranges": _stack_ragged(self._ranges),
            "ranges_length": np.array([r.size for r in self._ranges], dtype=np.int64),
            "mounts": np.asarray(self._mounts, dtype=np.float64).reshape(-1, 3),
            "inserts": np.asarray(self._inserts, dtype=np.float64).reshape(-1, 4),
        }
        state.update(prefixed("closer", self.closer.state_dict()))
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.closer = graph.LoopCloser.from_state_dict(section(state, "closer"), self.closer.config)
        self.corrections = int(state["corrections"])
        self.optimizations = int(state["optimizations"])
        flat = np.asarray(state["ranges"], dtype=np.float32)
        ends = np.cumsum(np.asarray(state["ranges_length"], dtype=np.int64))
        self._ranges = [chunk.copy() for chunk in np.split(flat, ends[:-1])] if ends.size else []
        self._mounts = [row.copy() for row in np.asarray(state["mounts"], dtype=np.float64)]
        self._inserts = [tuple(float(v) for v in row) for row in np.asarray(state["inserts"])]
        self._pending = None

    def _counted(self, correction: Correction) -> Correction:
        self.optimizations += 1
        return correction


def _stack_ragged(arrays: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(arrays) if arrays else np.zeros(0, dtype=np.float32)
