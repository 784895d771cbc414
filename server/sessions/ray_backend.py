"""Session engines as Ray actors: connect to the cluster, place the actors, end them.

Each live session's engine is an :class:`~server.sessions.engine_actor.EngineActor` holding
``ray_session_cpus`` of a node's CPUs. New sessions are spread over the nodes (Ray's ``SPREAD``
strategy); a session resumed after a failure goes to the live node that holds the fewest of this
server's actors, other than the one that failed (a soft preference: Ray may pick another).
The actors are this server's (not detached): they end with it, and its sessions' checkpoints
let it resume them (``POST /sessions/{id}/resume``) after a restart.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from server.errors import Unavailable
from server.sessions.backend import ResumeHooks
from server.sessions.engine_actor import EngineActor, EngineSpec
from server.sessions.engine_io import Engine
from server.sessions.remote_engine import RemoteEngine
from server.settings import Settings

log = logging.getLogger("slam.server")


def _connect(settings: Settings) -> None:
    """``ray.init`` as a client of the cluster, keeping the server's own SIGTERM handler.

    Ray sets one that exits at once; uvicorn's lets the server shut down, which writes the
    sessions' final checkpoints.
    """
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.getsignal(signal.SIGTERM) if main_thread else None
    ray.init(
        address=settings.ray_address,
        namespace=settings.ray_namespace,
        logging_level=logging.WARNING,
        log_to_driver=False,
    )
    if main_thread and previous is not None:
        signal.signal(signal.SIGTERM, previous)


class RayBackend:
    """Engines in Ray actors on the cluster at ``settings.ray_address``."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        if not ray.is_initialized():
            _connect(settings)
        self._actor_class = ray.remote(EngineActor)
        self._placed: Counter[str] = Counter()
        self._lock = threading.Lock()

    # --- SessionBackend -----------------------------------------------------------------

    def build(self, spec: EngineSpec, hooks: ResumeHooks) -> Engine:
        return self._remote(spec, None, hooks)

    def load(self, spec: EngineSpec, checkpoint: Path, hooks: ResumeHooks) -> Engine:
        return self._remote(spec, str(Path(checkpoint).resolve()), hooks)

    def release(self, engine: Engine) -> None:
        if isinstance(engine, RemoteEngine) and not engine.released:
            engine.release()
            with self._lock:
                self._placed[engine.node_id] -= 1

    def close(self) -> None:
        ray.shutdown()

    # --- placement ----------------------------------------------------------------------

    def _remote(self, spec: EngineSpec, first_checkpoint: str | None, hooks: ResumeHooks):
        def spawn(checkpoint: str | None, avoid: str | None) -> tuple[Any, str]:
            return self._spawn(spec, checkpoint or first_checkpoint, avoid)

        return RemoteEngine(spawn, hooks, self.settings.ray_call_timeout_s)

    def _spawn(self, spec: EngineSpec, checkpoint: str | None, avoid: str | None):
        """Start an actor (from ``checkpoint`` when given), away from node ``avoid``."""
        if not ray.is_initialized():  # shut down: Ray would start a local cluster of its own
            raise Unavailable("the server is not connected to its Ray cluster")
        strategy: Any = "SPREAD"
        if avoid is not None:
            target = self._least_loaded_node(avoid)
            if target is not None:
                strategy = NodeAffinitySchedulingStrategy(target, soft=True)
        actor = self._actor_class.options(
            num_cpus=self.settings.ray_session_cpus,
            scheduling_strategy=strategy,
            max_restarts=0,
            max_task_retries=0,
        ).remote(spec, checkpoint)
        try:
            node_id, _pid = ray.get(actor.where.remote(), timeout=self.settings.ray_start_timeout_s)
        except Exception as exc:
            ray.kill(actor, no_restart=True)
            raise Unavailable(f"no Ray node could start the session's engine: {exc}") from None
        with self._lock:
            self._placed[node_id] += 1
            if avoid is not None:  # the lost actor's place
                self._placed[avoid] -= 1
        return actor, node_id

    def _least_loaded_node(self, avoid: str) -> str | None:
        cpus = self.settings.ray_session_cpus
        alive = [
            node["NodeID"]
            for node in ray.nodes()
            if node["Alive"] and node["NodeID"] != avoid
            and node["Resources"].get("CPU", 0.0) >= cpus
        ]  # fmt: skip
        with self._lock:
            return min(alive, key=lambda node: self._placed[node], default=None)
