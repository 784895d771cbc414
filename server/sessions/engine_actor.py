"""The body of a session's Ray actor: one engine in its own process, on some node of a cluster.

:class:`EngineActor` is a plain class; :mod:`server.sessions.ray_backend` makes it a Ray actor
(``ray.remote(num_cpus=...)``), so that this module needs no Ray and a test can drive it
directly. Every method answers ``(value, map_version)``: the API server keeps the map counter
without a round trip of its own, since it reads it after every scan.
"""

from __future__ import annotations

import os
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.sessions import engine_io
from server.sessions.engine_io import Engine, MapSnapshot, Scene
from server.sessions.warmup import warm_up
from slamcore.engine import EngineConfig
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserSpec, Pose2D

CALLABLE = "callable"
"""The answer of :meth:`EngineActor.attribute` for a method (the caller then calls it)."""

Reply = tuple[Any, int]
"""What every actor method answers: its value and the engine's map version after it."""


@dataclass(frozen=True)
class EngineSpec:
    """How to build a session's engine from scratch (picklable: it travels to the actor).

    ``config`` is the validated mapping config (``mapping``) or the ``{"localization": ...}``
    overrides (``localization``, on ``map_grid``, from ``initial_pose`` in the map frame).
    """

    mode: str
    config: EngineConfig | dict[str, Any]
    laser: LaserSpec | None
    seed: int
    map_grid: OccupancyGrid | None = None
    initial_pose: Pose2D | None = None

    def build(self) -> Engine:
        if self.mode == "localization":
            assert isinstance(self.config, dict) and self.map_grid is not None
            return engine_io.build_localizer(
                self.config, self.map_grid, self.laser, self.seed, self.initial_pose
            )
        assert isinstance(self.config, EngineConfig)
        return engine_io.build_engine(self.config, self.laser, self.seed)


class EngineActor:
    """One session's engine: built from ``spec``, or loaded from ``checkpoint`` when given.

    ``checkpoint`` is a path on storage that every node shares (the server's data folder).
    ``warm`` runs the JIT warm-up first (about a second from the numba cache).
    Calls run one at a time, in the order one caller sent them (a Ray actor's guarantee). A
    scan's deferred filter update starts in a thread of the actor as soon as the scan's pose is
    answered, so that it runs while the answer travels; every call waits for it to end first
    (the engine is not thread-safe), and :meth:`finish_update` hands its estimate over.
    """

    def __init__(self, spec: EngineSpec, checkpoint: str | None = None, warm: bool = True) -> None:
        if warm:
            # A new worker process: load the compiled kernels now, not in the robot's first scan.
            warm_up()
        if checkpoint is not None:
            self.engine = engine_io.load_checkpoint(spec.mode, checkpoint)
        else:
            self.engine = spec.build()
        self._updates = ThreadPoolExecutor(max_workers=1, thread_name_prefix="filter-update")
        self._update: Future | None = None

    def _reply(self, value: Any) -> Reply:
        return value, engine_io.map_version(self.engine)

    def _settle(self) -> None:
        """Wait for a filter update still running (its result stays for finish_update)."""
        if self._update is not None:
            self._update.exception()

    def where(self) -> tuple[str, int]:
        """``(node id, process id)`` of this actor: which node holds the session."""
        import ray  # only ever called inside a Ray worker

        return ray.get_runtime_context().get_node_id(), os.getpid()

    def run(self, backlog: list[tuple[str, tuple]], name: str, args: tuple) -> Reply:
        """Feed the ``backlog`` of ``(method, args)`` (odometry, IMU) in order, then call ``name``.

        The API server sends odometry and IMU in the same message as the next scan: one round
        trip per scan instead of one per message, with the order of arrival kept.
        """
        self._settle()
        for method, method_args in backlog:
            getattr(self.engine, method)(*method_args)
        if not name:
            return self._reply(None)
        return self._reply(getattr(self.engine, name)(*args))

    def add_scan_deferred(self, backlog: list[tuple[str, tuple]], scan) -> Reply:
        """The backlog, then a scan whose filter update waits for :meth:`finish_update`.

        Answers ``((estimate, pending), map_version)``: ``pending`` says an update waits.
        """
        self.run(backlog, "", ())
        estimate, finish = engine_io.feed_deferred(self.engine, scan)
        version = engine_io.map_version(self.engine)
        self._update = None if finish is None else self._updates.submit(finish)
        return (estimate, finish is not None), version

    def finish_update(self) -> Reply:
        """The estimate of the update the last scan started (None when none was started)."""
        update, self._update = self._update, None
        return self._reply(None if update is None else update.result())

    def attribute(self, name: str) -> Reply:
        """The value of a plain attribute of the engine, or :data:`CALLABLE` for a method."""
        self._settle()
        value = getattr(self.engine, name)
        return self._reply(CALLABLE if callable(value) else value)

    def export_map(self, seq: int) -> Reply:
        """The map snapshot (:class:`MapSnapshot`), made here: ROS cells cross, not log-odds."""
        self._settle()
        snapshot: MapSnapshot = engine_io.export_map(self.engine, seq)
        return self._reply(snapshot)

    def export_scene(self, seq: int, max_particles: int, max_trajectory: int) -> Reply:
        self._settle()
        scene: Scene = engine_io.export_scene(self.engine, seq, max_particles, max_trajectory)
        return self._reply(scene)

    def save_checkpoint(self, path: str) -> Reply:
        """Write the engine's checkpoint to ``path`` on the shared storage."""
        self._settle()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        engine_io.save_checkpoint(self.engine, path)
        return self._reply(None)
