"""A session's engine that lives in a Ray actor: the :class:`Engine` the session's worker sees.

The session keeps everything it has in process (queue, checks, rate limits, publisher) and calls
this object from its worker thread only, as it would a local engine; each call waits for the
actor's answer in that thread, never on the event loop. Odometry and IMU are held back and go
with the next scan, in arrival order, so that a scan costs one round trip.

When the actor is gone (its node died, its process was killed, or it stopped answering within
``call_timeout_s``), the call that noticed starts a new actor from the session's last checkpoint
on another node, tells the session (``resumed``), and runs again there: the robot sees a short
gap, and the scan that met the failure gets its pose.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import ray
from ray.exceptions import GetTimeoutError, RayActorError

from server.errors import Unavailable
from server.sessions.backend import ResumeHooks
from server.sessions.engine_actor import CALLABLE

log = logging.getLogger("slam.server")

BACKLOG_LIMIT = 256
"""Odometry and IMU messages held back at most; past it they go on their own (no scans)."""

Spawn = Callable[[str | None, str | None], tuple[Any, str]]
"""``spawn(checkpoint, avoid_node) -> (actor, node id)``: a started actor (see ray_backend)."""


class RemoteEngine:
    """The :class:`slamcore.engine.protocol.Engine` contract, answered by a Ray actor.

    Attributes not written out here (``laser``, ``config``, ``memory_bytes``, ...) are read
    from the actor by name, so any engine method works; a method the engine lacks raises
    ``AttributeError``, as a local engine would.
    """

    def __init__(self, spawn: Spawn, hooks: ResumeHooks, call_timeout_s: float) -> None:
        self._spawn = spawn
        self._hooks = hooks
        self.call_timeout_s = call_timeout_s
        self._backlog: list[tuple[str, tuple]] = []
        self._map_version = 0
        self._methods: set[str] = set()
        self._resumed_unreported = False
        self._last_estimate: Any = None
        self.resumes = 0
        self.released = False
        self.actor, self.node_id = spawn(None, None)
        self.tile_size = int(self._invoke("attribute", "tile_size"))

    # --- calls --------------------------------------------------------------------------

    def _invoke(self, method: str, *args: Any) -> Any:
        """Call ``method`` on the actor and wait; on a lost actor resume, then call once more."""
        for attempt in range(2):
            try:
                ref = getattr(self.actor, method).remote(*args)
                value, self._map_version = ray.get(ref, timeout=self.call_timeout_s)
                return value
            except (RayActorError, GetTimeoutError) as exc:
                if attempt or self.released:  # a stopped session's actor is gone for good
                    raise Unavailable(f"the session's engine is unavailable: {exc}") from None
                self._resume(exc)
        raise AssertionError("unreachable")

    def _resume(self, cause: Exception) -> None:
        """Start a new actor from the last checkpoint, away from the node that failed."""
        failed = self.node_id
        log.warning(
            "engine actor on node %s lost (%s): resuming", failed[:12], type(cause).__name__
        )
        with contextlib.suppress(Exception):  # it is most likely dead already
            ray.kill(self.actor, no_restart=True)
        checkpoint = self._hooks.find_checkpoint()
        self.actor, self.node_id = self._spawn(
            None if checkpoint is None else str(Path(checkpoint).resolve()), failed
        )
        self.resumes += 1
        self._resumed_unreported = True
        self._hooks.resumed(self.node_id, checkpoint is not None)

    def _run(self, name: str, *args: Any) -> Any:
        backlog, self._backlog = self._backlog, []
        return self._invoke("run", backlog, name, args)

    def _mark(self, estimate: Any) -> Any:
        """Tag the first estimate after a resume (``diagnostics["resumed"]``) for its reply."""
        if estimate is not None and self._resumed_unreported:
            estimate.diagnostics["resumed"] = True
            self._resumed_unreported = False
        if estimate is not None:
            self._last_estimate = estimate
        return estimate

    # --- the Engine contract ------------------------------------------------------------

    def add_odometry(self, odom: Any) -> None:
        self._hold("add_odometry", odom)

    def add_imu(self, imu: Any) -> None:
        self._hold("add_imu", imu)

    def _hold(self, method: str, message: Any) -> None:
        self._backlog.append((method, (message,)))
        if len(self._backlog) >= BACKLOG_LIMIT:
            self._run("")

    def add_scan(self, scan: Any) -> Any:
        return self._mark(self._run("add_scan", scan))

    def add_scan_deferred(self, scan: Any) -> tuple[Any, Callable[[], Any] | None]:
        """The scan's tracked pose now; its filter update (if due) for the session to run next."""
        backlog, self._backlog = self._backlog, []
        estimate, pending = self._invoke("add_scan_deferred", backlog, scan)
        return self._mark(estimate), (self._finish_update if pending else None)

    def set_background_updates(self, enabled: bool, nice: int = 0) -> bool:
        """Off: the actor already starts a deferred update once the scan is answered, and the
        session waits for it only with its next message (see ``engine_actor``)."""
        return False

    def _finish_update(self) -> Any:
        # None: the actor that held the update was lost; the resumed one has nothing pending.
        return self._mark(self._invoke("finish_update")) or self._last_estimate

    @property
    def map_version(self) -> int:
        return self._map_version

    def export_map(self, seq: int) -> Any:
        """A map snapshot made in the actor (see ``engine_io.export_map``)."""
        if self._backlog:
            self._run("")
        return self._invoke("export_map", seq)

    def export_scene(self, seq: int, max_particles: int, max_trajectory: int) -> Any:
        if self._backlog:
            self._run("")
        return self._invoke("export_scene", seq, max_particles, max_trajectory)

    def save_checkpoint(self, path: str | Path) -> None:
        """The actor writes the checkpoint itself: ``path`` must be on storage all nodes share."""
        if self._backlog:
            self._run("")
        self._invoke("save_checkpoint", str(Path(path).resolve()))

    def release(self) -> None:
        """End the actor (the session stopped): a call still waiting fails, nothing resumes."""
        self.released = True
        with contextlib.suppress(Exception):
            ray.kill(self.actor, no_restart=True)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):  # pickling and copying probe dunders; never the actor's
            raise AttributeError(name)
        if name in self._methods:
            return partial(self._run, name)
        value = self._invoke("attribute", name)
        if isinstance(value, str) and value == CALLABLE:
            self._methods.add(name)
            return partial(self._run, name)
        return value
