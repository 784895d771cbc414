"""The server's only contact with :mod:`slamcore.engine`: build, load, feed, read, convert.

Every engine the server runs is made here (through :mod:`slamcore.engine.build`) and every read
of its state goes through these functions, typed against the :class:`Engine` protocol. They run
in the session's worker thread (an engine is single-threaded and not thread-safe), except the
config checks and the plain conversions, which touch no engine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slamcore.engine import EngineConfig
from slamcore.engine.adaptive_mcl import score_summary
from slamcore.engine.build import build_engine as _build_mapping_engine
from slamcore.engine.build import build_localizer as _build_localizer
from slamcore.engine.build import load_engine, load_localizer
from slamcore.engine.config import LocalizationSessionConfig, merge
from slamcore.engine.localization import MonteCarloLocalizer
from slamcore.engine.protocol import Engine, SensorMessage, feed
from slamcore.engine.replay import laser_spec_from_log, log_records
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserScan, LaserSpec, Pose2D, PoseEstimate

__all__ = [
    "Engine",
    "MapSnapshot",
    "Scene",
    "SensorMessage",
    "build_config",
    "build_engine",
    "build_localizer",
    "check_localization_config",
    "export_grid_and_trajectory",
    "export_localization",
    "export_loops",
    "export_map",
    "export_scene",
    "feed",
    "feed_deferred",
    "finite_or_none",
    "laser_spec_from_log",
    "load_checkpoint",
    "localization_state",
    "log_records",
    "map_version",
    "memory_bytes",
    "pose_to_dict",
    "run_updates_in_background",
    "save_checkpoint",
    "score_summary",
    "set_initial_pose",
    "shed_particles",
    "start_global_localization",
]


@dataclass(frozen=True, slots=True)
class MapSnapshot:
    """An immutable copy of the best map in ROS int8 cells (row 0 = lowest y), shape (H, W)."""

    seq: int
    version: int
    resolution: float
    origin: tuple[float, float]
    tile_size: int
    cells: np.ndarray
    created: float

    @property
    def width(self) -> int:
        return int(self.cells.shape[1])

    @property
    def height(self) -> int:
        return int(self.cells.shape[0])

    @property
    def geometry(self) -> tuple[float, float, float, int, int, int]:
        return (self.resolution, *self.origin, self.width, self.height, self.tile_size)


@dataclass(frozen=True, slots=True)
class Scene:
    """Particles (N, 3) and weights (N,), trajectory (n, 4) t x y theta, scan end points (m, 2),
    loop-closure edges (k, 4) anchor x y, node x y (map frame, m; empty without loop closure)."""

    seq: int
    particle_poses: np.ndarray
    particle_weights: np.ndarray
    trajectory: np.ndarray
    scan_world: np.ndarray
    loops: np.ndarray


# Counters of ``diagnostics["loop_closure"]`` that pose messages carry.
LOOP_CLOSURE_COUNTERS = ("closures", "corrections", "optimizations", "nodes")


# --- configuration and building -----------------------------------------------------------


def build_config(overrides: dict[str, Any], default_particles: int | None = None) -> EngineConfig:
    """Mapping config from nested overrides; raises pydantic ``ValidationError`` on bad fields.

    ``default_particles`` sets ``filter.particles`` unless the overrides set it. Loop closure
    optimizes in a worker thread (``loop_closure.background``) unless the overrides say
    otherwise: a live session's filter never waits for an optimization.
    """
    defaults: dict[str, Any] = {"loop_closure": {"background": True}}
    if default_particles is not None:
        defaults["filter"] = {"particles": default_particles}
    return EngineConfig().with_overrides(merge(defaults, overrides))


def build_engine(config: EngineConfig, laser: LaserSpec | None, seed: int) -> Engine:
    """A mapping engine; ``laser`` None takes the geometry of the first scan."""
    return _build_mapping_engine(config, laser=laser, seed=seed)


def build_localizer(
    overrides: dict[str, Any],
    grid: OccupancyGrid,
    laser: LaserSpec | None,
    seed: int,
    initial_pose: Pose2D | None = None,
) -> Engine:
    """A Monte Carlo localizer on ``grid``; ``overrides`` is ``{"localization": {...}}``.

    Without ``initial_pose`` it starts by global localization. Raises pydantic
    ``ValidationError`` naming the bad field (e.g. ``localization.particles``).
    """
    config = LocalizationSessionConfig.model_validate(overrides).localization
    return _build_localizer(grid, config, laser=laser, seed=seed, initial_pose=initial_pose)


def check_localization_config(overrides: dict[str, Any]) -> None:
    """Raise pydantic ``ValidationError`` naming the bad field of localization overrides."""
    LocalizationSessionConfig.model_validate(overrides)


def load_checkpoint(mode: str, path: str | Path) -> Engine:
    """The engine of a ``mapping`` or ``localization`` session rebuilt from its checkpoint."""
    return load_localizer(path) if mode == "localization" else load_engine(path)


def save_checkpoint(engine: Engine, path: str | Path) -> None:
    engine.save_checkpoint(path)


# --- localization commands ----------------------------------------------------------------


def set_initial_pose(
    engine: MonteCarloLocalizer,
    pose: Pose2D,
    sigma_xy: float | None = None,
    sigma_theta: float | None = None,
) -> None:
    """Re-spread the particles about ``pose`` (map frame); a missing sigma (m, rad) keeps the
    config's, both missing keep the config's covariance (ROS ``/initialpose``)."""
    covariance = None
    if sigma_xy is not None or sigma_theta is not None:
        sigma_xy = sigma_xy or engine.config.initial_sigma_xy
        sigma_theta = sigma_theta or engine.config.initial_sigma_theta
        covariance = [[sigma_xy**2, 0, 0], [0, sigma_xy**2, 0], [0, 0, sigma_theta**2]]
    engine.set_initial_pose(pose, covariance)


def start_global_localization(engine: MonteCarloLocalizer) -> None:
    """Spread the particles over the map's free space; ``ValueError`` when it has none."""
    engine.start_global_localization()


# --- conversions for the wire (no engine involved) ------------------------------------------


def feed_deferred(
    engine: Engine, scan: LaserScan
) -> tuple[PoseEstimate, Callable[[], PoseEstimate] | None]:
    """A scan's estimate now and its filter update for later (worker thread).

    Engines with ``add_scan_deferred`` (:class:`slamcore.engine.slam.SlamEngine`) answer a
    scan that triggers a filter update with the tracked pose and return the update as a
    callable, which must run before the engine gets anything else; other engines (the
    localizer) process the scan at once and return None for it.
    """
    deferred = getattr(engine, "add_scan_deferred", None)
    if deferred is None:
        return engine.add_scan(scan), None
    return deferred(scan)


def run_updates_in_background(engine: Engine, enabled: bool, nice: int = 0) -> bool:
    """Let the engine run its deferred filter updates in a thread of its own; whether it does.

    ``nice`` > 0 runs that thread at a lower CPU priority (setting ``filter_update_nice``).

    Then :func:`feed_deferred` returns no update to run: the engine tracks the next scans while
    its update runs, so a robot's replies no longer wait for its own update (engines without
    ``set_background_updates``, and mapping with loop closure, stay as they are).
    """
    switch = getattr(engine, "set_background_updates", None)
    return bool(switch(enabled, nice=nice)) if switch is not None else False


def finite_or_none(value: Any) -> float | None:
    """JSON cannot carry NaN or inf: map them to null."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def pose_to_dict(estimate: PoseEstimate, latency_s: float | None = None) -> dict[str, Any]:
    """JSON-safe pose message body (non-finite numbers become null)."""
    covariance = np.asarray(estimate.covariance, dtype=np.float64).ravel()
    return {
        "timestamp": finite_or_none(estimate.timestamp),
        "x": finite_or_none(estimate.x),
        "y": finite_or_none(estimate.y),
        "theta": finite_or_none(estimate.theta),
        "covariance": [finite_or_none(v) for v in covariance[:9]],
        "n_effective": finite_or_none(estimate.n_effective),
        "updated": bool(estimate.updated),
        "filter_update_pending": estimate.diagnostics.get("filter_update") == "pending",
        # pending (this scan's update runs next), running (tracked beside a background update),
        # postponed (due, but one still runs), or None.
        "filter_update": estimate.diagnostics.get("filter_update"),
        "match_score": finite_or_none(estimate.match_score),
        "elapsed_s": finite_or_none(estimate.elapsed_s),
        "latency_s": finite_or_none(latency_s) if latency_s is not None else None,
        "sensor_weights": {str(k): finite_or_none(v) for k, v in estimate.sensor_weights.items()},
        "degradation": _degradation(estimate.diagnostics),
        "slip": bool(_frontend(estimate.diagnostics).get("slip", False)),
        "resumed": bool(estimate.diagnostics.get("resumed", False)),
        "loop_closure": _loop_closure(estimate.diagnostics),
        **localization_state(estimate.diagnostics),
    }


def export_localization(engine: Engine) -> tuple[np.ndarray, np.ndarray, int]:
    """A localizer's trajectory (n, 4) t x y theta, the localization score (n,) of each row
    and how often it relocalized (worker thread)."""
    if not isinstance(engine, MonteCarloLocalizer):
        raise TypeError("not a localization engine")
    return engine.trajectory(), engine.scores(), engine.n_relocalizations


def localization_state(diagnostics: dict[str, Any]) -> dict[str, Any]:
    """VDA 5050's ``localizationScore`` (0 to 1) and ``positionInitialized`` of a localizer's
    estimate; both None for a mapping engine, which does not score itself."""
    score = diagnostics.get("localization_score")
    initialized = diagnostics.get("position_initialized")
    return {
        "localizationScore": None if score is None else finite_or_none(score),
        "positionInitialized": None if initialized is None else bool(initialized),
    }


def _frontend(diagnostics: dict[str, Any]) -> dict[str, Any]:
    frontend = diagnostics.get("frontend")
    return frontend if isinstance(frontend, dict) else {}


def _degradation(diagnostics: dict[str, Any]) -> float | None:
    """Degradation degree in [0, 1] when the engine runs a detector, else None."""
    value = diagnostics.get("degradation")
    return None if value is None else finite_or_none(value)


def _loop_closure(diagnostics: dict[str, Any]) -> dict[str, int] | None:
    """Loop-closure counters (closures, corrections, optimizations, nodes) when the engine
    closes loops and this estimate came from a filter update, else None."""
    report = diagnostics.get("loop_closure")
    if not isinstance(report, dict):
        return None
    return {key: int(report.get(key, 0)) for key in LOOP_CLOSURE_COUNTERS}


# --- reading an engine (worker thread) ------------------------------------------------------


def memory_bytes(engine: Engine) -> int:
    """Map memory the engine holds now (0 for engines that do not say)."""
    measure = getattr(engine, "memory_bytes", None)
    return int(measure()) if measure is not None else 0


def shed_particles(engine: Engine) -> tuple[int, int]:
    """Halve a mapping engine's particles (at least one stays): ``(before, after)``."""
    before = len(engine.particles()[1])
    reduce = getattr(engine, "reduce_particles", None)
    if reduce is None or before <= 1:
        return before, before
    return before, int(reduce(max(before // 2, 1)))


def map_version(engine: Engine) -> int:
    """The engine's map counter: it increases whenever the best map changes."""
    return int(engine.map_version)


def export_map(engine: Engine, seq: int) -> MapSnapshot:
    """Copy the engine's best map as ROS int8 cells."""
    exporter = getattr(engine, "export_map", None)  # an engine elsewhere makes its own
    if exporter is not None:
        return exporter(seq)
    grid = engine.occupancy_grid()
    cells = np.ascontiguousarray(grid.to_ros(), dtype=np.int8).copy()
    cells.setflags(write=False)
    return MapSnapshot(
        seq=seq,
        version=int(engine.map_version),
        resolution=float(grid.resolution),
        origin=(float(grid.origin[0]), float(grid.origin[1])),
        tile_size=int(engine.tile_size),
        cells=cells,
        created=time.time(),
    )


def export_scene(engine: Engine, seq: int, max_particles: int, max_trajectory: int) -> Scene:
    """Copy particles, trajectory and the last scan (subsampled for the wire)."""
    exporter = getattr(engine, "export_scene", None)  # an engine elsewhere makes its own
    if exporter is not None:
        return exporter(seq, max_particles, max_trajectory)
    poses, weights = engine.particles()
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    weights = np.asarray(weights, dtype=np.float64).ravel()
    if max_particles and poses.shape[0] > max_particles:
        pick = np.argsort(weights)[::-1][:max_particles]
        poses, weights = poses[pick], weights[pick]
    trajectory = np.asarray(engine.trajectory(), dtype=np.float64).reshape(-1, 4)
    if trajectory.shape[0] > max_trajectory:
        index = np.unique(np.linspace(0, trajectory.shape[0] - 1, max_trajectory).astype(np.int64))
        trajectory = trajectory[index]
    scan = np.asarray(engine.last_scan_world(), dtype=np.float64).reshape(-1, 2)
    loops = export_loops(engine)
    return Scene(seq, poses.copy(), weights.copy(), trajectory.copy(), scan.copy(), loops)


def export_loops(engine: Engine) -> np.ndarray:
    """Accepted loop closures as (k, 4) anchor x y, node x y in the map frame (m), finite rows
    only; empty for engines without loop closure (a localizer, or ``loop_closure.enabled`` off)."""
    segments = getattr(engine, "loop_segments", None)
    if segments is None:
        return np.zeros((0, 4))
    loops = np.asarray(segments(), dtype=np.float64).reshape(-1, 4)
    return np.ascontiguousarray(loops[np.isfinite(loops).all(axis=1)])


def export_grid_and_trajectory(engine: Engine) -> tuple[OccupancyGrid, np.ndarray]:
    """The best map and its trajectory (n, 4) t x y theta, for saving as a map."""
    return engine.occupancy_grid(), np.asarray(engine.trajectory())
