"""The one place that assembles engines from their configuration.

Callers outside the engine (server, CLI, benchmarks, tests) make engines only here:

- :func:`build_engine` makes a mapping engine (:class:`slamcore.engine.SlamEngine`);
- :func:`load_engine` rebuilds one from a checkpoint;
- :func:`build_localizer` / :func:`load_localizer` do the same for localization on a map.
"""

from __future__ import annotations

from pathlib import Path

from slamcore.engine.config import EngineConfig
from slamcore.engine.localization import LocalizationConfig, MonteCarloLocalizer
from slamcore.engine.slam import SlamEngine
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserSpec, Pose2D

__all__ = ["build_engine", "load_engine", "build_localizer", "load_localizer"]


def build_engine(
    config: EngineConfig | None = None, laser: LaserSpec | None = None, seed: int = 0
) -> SlamEngine:
    """A mapping engine for ``config`` (defaults: GMapping's), with its variants' hooks.

    ``laser`` None takes the geometry of the first scan; ``seed`` seeds the engine's only
    random generator (same input and seed give the same output).
    """
    return SlamEngine(config or EngineConfig(), laser=laser, seed=seed)


def load_engine(path: str | Path) -> SlamEngine:
    """A mapping engine rebuilt from :meth:`SlamEngine.save_checkpoint`, bit for bit."""
    return SlamEngine.load_checkpoint(path)


def build_localizer(
    grid: OccupancyGrid,
    config: LocalizationConfig | None = None,
    laser: LaserSpec | None = None,
    seed: int = 0,
    initial_pose: Pose2D | None = None,
    initial_covariance=None,
) -> MonteCarloLocalizer:
    """A Monte Carlo localizer on ``grid``; no ``initial_pose`` starts global localization."""
    return MonteCarloLocalizer(
        grid,
        config or LocalizationConfig(),
        laser=laser,
        seed=seed,
        initial_pose=initial_pose,
        initial_covariance=initial_covariance,
    )


def load_localizer(path: str | Path) -> MonteCarloLocalizer:
    """A localizer rebuilt from its checkpoint."""
    return MonteCarloLocalizer.load_checkpoint(path)
