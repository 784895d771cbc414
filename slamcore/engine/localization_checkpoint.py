"""Checkpoints of the Monte Carlo localizer: its map, particles and counters in one ``.npz``.

Saved: the configuration, the laser, the seed and the random generator's state, the fixed map
(log-odds and geometry), the particles and their log-weights, the reported pose, the trajectory
and the odometry poses the next motion counts from. The odometry front-end is not saved: a
resumed localizer waits for fresh odometry, then goes on from the saved particles. No pickles.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from slamcore.engine.checkpoint import _laser_from_dict, _laser_to_dict
from slamcore.grid import OccupancyGrid
from slamcore.types import Pose2D

__all__ = ["save_localizer", "load_localizer", "CHECKPOINT_KIND"]

CHECKPOINT_KIND = "monte_carlo_localizer"


def save_localizer(localizer, path: str | Path) -> None:
    """Write ``localizer`` (a :class:`MonteCarloLocalizer`) to ``path`` (written atomically)."""
    grid = localizer.grid
    meta = {
        "kind": CHECKPOINT_KIND,
        "config": localizer.config.model_dump(mode="json"),
        "laser": None if localizer.laser is None else _laser_to_dict(localizer.laser),
        "seed": localizer.seed,
        "rng": localizer.rng.bit_generator.state,
        "step": localizer.step,
        "n_scans": localizer.n_scans,
        "n_resamples": localizer.n_resamples,
        "force_update": localizer._force_update,
        "grid": {
            "resolution": grid.resolution,
            "origin": list(grid.origin),
            "origin_yaw": grid.origin_yaw,
        },
    }
    arrays = {
        "meta": np.array(json.dumps(meta)),
        "grid_log_odds": grid.log_odds,
        "poses": localizer.poses,
        "log_weights": localizer.log_weights,
        "pose": localizer._pose,
        "pose_at_update": localizer._pose_at_update,
        "records": localizer.trajectory(),
        "last_scan_world": localizer._last_scan_world,
    }
    for name in ("update_odom", "last_odom"):
        value = getattr(localizer, f"_{name}")
        if value is not None:
            arrays[name] = value
    path = Path(path)
    staged = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(staged, **arrays)
    staged.replace(path)


def load_localizer(path: str | Path):
    """Rebuild a :class:`MonteCarloLocalizer` from :func:`save_localizer`."""
    from slamcore.engine.localization import LocalizationConfig, MonteCarloLocalizer

    with np.load(Path(path), allow_pickle=False) as data:
        arrays = {key: data[key] for key in data.files}
    meta = json.loads(str(arrays["meta"]))
    if meta.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"{path}: not a localizer checkpoint")
    geometry = meta["grid"]
    grid = OccupancyGrid(
        geometry["resolution"],
        origin=tuple(geometry["origin"]),
        origin_yaw=geometry["origin_yaw"],
        grow=False,
    )
    grid.log_odds = np.ascontiguousarray(arrays["grid_log_odds"], dtype=np.float32)
    laser = None if meta["laser"] is None else _laser_from_dict(meta["laser"])
    config = LocalizationConfig.model_validate(meta["config"])
    localizer = MonteCarloLocalizer(grid, config, laser, meta["seed"], initial_pose=Pose2D())
    localizer.rng.bit_generator.state = meta["rng"]
    localizer.step, localizer.n_scans = meta["step"], meta["n_scans"]
    localizer.n_resamples = meta["n_resamples"]
    localizer.poses = np.ascontiguousarray(arrays["poses"])
    localizer.log_weights = arrays["log_weights"].copy()
    localizer._pose, localizer._pose_at_update = arrays["pose"], arrays["pose_at_update"]
    localizer._records = [tuple(row) for row in arrays["records"].tolist()]
    localizer._last_scan_world = arrays["last_scan_world"]
    localizer._update_odom = arrays.get("update_odom")
    localizer._last_odom = arrays.get("last_odom")
    localizer._force_update = bool(meta["force_update"])
    return localizer
