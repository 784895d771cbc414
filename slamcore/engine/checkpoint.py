"""Checkpoints: the whole filter state in one ``.npz`` file, resumable bit for bit.

What is saved: the configuration, the laser, the seed and the random generator's state
(``bit_generator.state``), the particles (poses, log-weights, trajectory tree), every particle's
map (``TiledMapSet.state_dict``), the per-scan trajectory records, the motion front-end's state
and the engine's counters. A run resumed from a checkpoint continues exactly as the
uninterrupted run would (``tests/test_checkpoint.py`` checks it bit for bit).

Layout: numpy arrays under prefixed keys (``particles.*``, ``maps.*``, ``records.*``,
``engine.*``, ``frontend.*``) plus one JSON string ``meta``. Front-ends that offer
``state_dict()`` / ``load_state_dict(state)`` are saved through them; the raw odometry front-end
is saved field by field; any other front-end is pickled (``frontend.pickle``), so load only
checkpoints that you trust.
"""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np

from slamcore.fusion.base import RawOdometry
from slamcore.types import LaserSpec, Pose2D

__all__ = ["save_checkpoint", "load_checkpoint", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = 1


def save_checkpoint(engine, path: str | Path) -> None:
    """Write ``engine``'s whole state to ``path`` (``.npz``; written atomically)."""
    arrays: dict[str, np.ndarray] = {}
    for key, value in engine.particle_set.state_dict().items():
        arrays[f"particles.{key}"] = np.asarray(value)
    for key, value in engine.maps.state_dict().items():
        arrays[f"maps.{key}"] = np.asarray(value)
    arrays["records.t"] = np.asarray(engine._records_t, dtype=np.float64)
    arrays["records.step"] = np.asarray(engine._records_step, dtype=np.int64)
    arrays["records.offset"] = np.asarray(engine._records_offset, dtype=np.float64).reshape(-1, 3)
    arrays["engine.odom_correction"] = engine._odom_correction
    arrays["engine.update_odom"] = engine._update_odom
    arrays["engine.travel"] = engine._travel
    arrays["engine.pose"] = engine._pose
    arrays["engine.last_scan_world"] = engine._last_scan_world
    if engine._last_odom is not None:
        arrays["engine.last_odom"] = engine._last_odom
    frontend_kind = _save_frontend(engine.frontend, arrays)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "config": engine.config.to_dict(),
        "laser": None if engine.laser is None else _laser_to_dict(engine.laser),
        "seed": engine.seed,
        "rng": engine.rng.bit_generator.state,
        "step": engine.step,
        "n_scans": engine.n_scans,
        "n_resamples": engine.n_resamples,
        "update_time": engine._update_time,
        "best": engine._best,
        "lineage_version": engine._lineage_version,
        "guard": dict(engine.guard._last),
        "frontend": frontend_kind,
    }
    arrays["meta"] = np.array(json.dumps(meta))
    path = Path(path)
    partial = path.with_name(path.name + ".partial")
    with open(partial, "wb") as handle:
        np.savez(handle, **arrays)
    partial.replace(path)


def load_checkpoint(path: str | Path, **hooks):
    """Rebuild a :class:`SlamEngine` saved by :func:`save_checkpoint`.

    ``hooks`` (``refine``, ``score_weighting``, ``resampler``) are passed to the engine: code
    is not stored in checkpoints.
    """
    from slamcore.engine.config import EngineConfig
    from slamcore.engine.particles import ParticleSet
    from slamcore.engine.slam import SlamEngine
    from slamcore.engine.tilemap import TiledMapSet

    with np.load(Path(path), allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: unknown checkpoint format {meta.get('format')!r}")
    config = EngineConfig.model_validate(meta["config"])
    laser = None if meta["laser"] is None else _laser_from_dict(meta["laser"])
    engine = SlamEngine(config, laser=laser, seed=meta["seed"], **hooks)
    engine.rng.bit_generator.state = meta["rng"]
    engine.particle_set = ParticleSet.from_state_dict(_section(arrays, "particles"))
    engine.maps = TiledMapSet.from_state_dict(_section(arrays, "maps"))
    engine._records_t = [float(v) for v in arrays["records.t"]]
    engine._records_step = [int(v) for v in arrays["records.step"]]
    engine._records_offset = [tuple(float(v) for v in row) for row in arrays["records.offset"]]
    engine._odom_correction = arrays["engine.odom_correction"].copy()
    engine._update_odom = arrays["engine.update_odom"].copy()
    engine._travel = arrays["engine.travel"].copy()
    engine._pose = arrays["engine.pose"].copy()
    engine._last_scan_world = arrays["engine.last_scan_world"].copy()
    last_odom = arrays.get("engine.last_odom")
    engine._last_odom = None if last_odom is None else last_odom.copy()
    engine.step = int(meta["step"])
    engine.n_scans = int(meta["n_scans"])
    engine.n_resamples = int(meta["n_resamples"])
    engine._update_time = float(meta["update_time"])
    engine._best = int(meta["best"])
    engine._lineage_version = int(meta["lineage_version"])
    engine.guard._last = {k: float(v) for k, v in meta["guard"].items()}
    _load_frontend(engine, meta["frontend"], _section(arrays, "frontend"))
    return engine


def _section(arrays: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    start = prefix + "."
    return {key[len(start) :]: value for key, value in arrays.items() if key.startswith(start)}


def _save_frontend(frontend, arrays: dict[str, np.ndarray]) -> str:
    if hasattr(frontend, "state_dict") and hasattr(frontend, "load_state_dict"):
        for key, value in frontend.state_dict().items():
            arrays[f"frontend.{key}"] = np.asarray(value)
        return "state_dict"
    if type(frontend) is RawOdometry:
        arrays["frontend.times"] = np.asarray(frontend._times, dtype=np.float64)
        arrays["frontend.poses"] = np.asarray(frontend._poses, dtype=np.float64).reshape(-1, 3)
        return "raw"
    arrays["frontend.pickle"] = np.frombuffer(pickle.dumps(frontend), dtype=np.uint8)
    return "pickle"


def _load_frontend(engine, kind: str, state: dict[str, np.ndarray]) -> None:
    if kind == "state_dict":
        engine.frontend.load_state_dict(state)
    elif kind == "raw":
        engine.frontend._times = [float(t) for t in state["times"]]
        engine.frontend._poses = [row.copy() for row in state["poses"]]
    elif kind == "pickle":
        engine.frontend = pickle.loads(state["pickle"].tobytes())
    else:
        raise ValueError(f"unknown front-end state kind {kind!r}")


def _laser_to_dict(laser: LaserSpec) -> dict:
    return {
        "n_beams": laser.n_beams,
        "angle_min": laser.angle_min,
        "angle_increment": laser.angle_increment,
        "range_min": laser.range_min,
        "range_max": laser.range_max,
        "mount": [laser.mount.x, laser.mount.y, laser.mount.theta],
    }


def _laser_from_dict(data: dict) -> LaserSpec:
    return LaserSpec(
        int(data["n_beams"]),
        float(data["angle_min"]),
        float(data["angle_increment"]),
        float(data["range_min"]),
        float(data["range_max"]),
        Pose2D(*(float(v) for v in data["mount"])),
    )
