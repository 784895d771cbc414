"""Labelled particle clouds from simulator runs, for training and comparing the detectors.

The adaptive compensation paper trains its MLP on particle clouds labelled degraded or not. Here
the clouds come from the engine itself running on simulated worlds: ``corridor`` and ``loop``
(long smooth corridors) are labelled degraded, ``office`` and ``hospital`` (rooms, doors,
furniture) not degraded. For each filter update the scan-match modes of all particles (the
cloud the detector sees inside the engine) and the best particle's Gauss-Newton Hessian are
recorded, so that the MLP and the Hessian detector are compared on exactly the same data.

Labels are per world, so they are noisy: a corner of ``loop`` constrains both axes, a long
hospital corridor does not. The scores measured on them are therefore a lower bound of what a
detector does against a per-scan truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

__all__ = ["DEGRADED_WORLDS", "CloudSet", "simulate_clouds", "build_dataset"]

DEGRADED_WORLDS: dict[str, int] = {"corridor": 1, "loop": 1, "office": 0, "hospital": 0}
"""World name -> label (1 = degraded)."""


@dataclass
class CloudSet:
    """``clouds`` (M, N, 3) scan-match modes per update (m, rad); ``hessians`` (M, 3, 3) of
    the best-scoring particle; ``labels`` (M,) int; ``groups`` (M,) run id (world, seed)."""

    clouds: np.ndarray
    hessians: np.ndarray
    labels: np.ndarray
    groups: np.ndarray
    names: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    @classmethod
    def concatenate(cls, parts: list[CloudSet]) -> CloudSet:
        names: list[str] = []
        groups = []
        for part in parts:
            groups.append(part.groups + len(names))
            names.extend(part.names)
        return cls(
            np.concatenate([p.clouds for p in parts]),
            np.concatenate([p.hessians for p in parts]),
            np.concatenate([p.labels for p in parts]),
            np.concatenate(groups),
            names,
        )

    def subset(self, mask: np.ndarray) -> CloudSet:
        return CloudSet(
            self.clouds[mask], self.hessians[mask], self.labels[mask], self.groups[mask], self.names
        )

    def save(self, path: str | Path) -> None:
        np.savez_compressed(
            path,
            clouds=self.clouds,
            hessians=self.hessians,
            labels=self.labels,
            groups=self.groups,
            names=np.array(self.names),
        )

    @classmethod
    def load(cls, path: str | Path) -> CloudSet:
        with np.load(path) as data:
            return cls(
                data["clouds"],
                data["hessians"],
                data["labels"],
                data["groups"],
                [str(n) for n in data["names"]],
            )


class _Recorder:
    """Match observer (``build_engine(..., match_observers=[...])``): keeps every match."""

    def __init__(self) -> None:
        self.clouds: list[np.ndarray] = []
        self.hessians: list[np.ndarray] = []

    def observe(self, starts: np.ndarray, batch, n_score_points: int = 0) -> None:
        poses = np.asarray(batch.poses, dtype=np.float64)
        if poses.shape[0] < 2 or not np.any(batch.ok):
            return
        best = int(np.argmax(np.where(batch.ok, batch.scores, -np.inf)))
        self.clouds.append(poses.copy())
        self.hessians.append(np.asarray(batch.hessians[best], dtype=np.float64).copy())


def simulate_clouds(
    world_name: str,
    seed: int = 0,
    particles: int = 30,
    duration_s: float | None = None,
    lidar: str = "tim781",
) -> CloudSet:
    """Run the baseline engine on a simulated world and record one cloud per filter update.

    Tracking between updates is switched off (it does not change the filter and costs most of
    the run time). ``duration_s`` cuts the route short (None = whole route).
    """
    label = DEGRADED_WORLDS[world_name]
    world = make_world(world_name, seed=seed)
    sim = Simulator(world, lidar=LIDAR_PRESETS[lidar], seed=seed)
    config = EngineConfig()
    config.filter.particles = particles
    config.tracking.enabled = False
    recorder = _Recorder()
    engine = build_engine(config, sim.laser_spec, seed, match_observers=[recorder])
    for event in sim.stream(duration_s=duration_s):
        feed(engine, event.message)
    m = len(recorder.clouds)
    clouds = np.array(recorder.clouds).reshape(m, particles, 3)
    hessians = np.array(recorder.hessians).reshape(m, 3, 3)
    return CloudSet(
        clouds, hessians, np.full(m, label), np.zeros(m, dtype=np.int64), [f"{world_name}:{seed}"]
    )


def build_dataset(
    seeds: tuple[int, ...] = (0, 1),
    worlds: tuple[str, ...] = tuple(DEGRADED_WORLDS),
    duration_s: float | None = 150.0,
    particles: int = 30,
) -> CloudSet:
    """Clouds of every world and seed, concatenated (one group per run)."""
    parts = [
        simulate_clouds(world, seed, particles, duration_s) for seed in seeds for world in worlds
    ]
    return CloudSet.concatenate(parts)
