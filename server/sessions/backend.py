"""Where a live session's engine runs: in this process (the default) or in a Ray actor.

The session manager asks its backend for an engine and hands it back when the session stops;
everything else about a session (queue, checks, publisher, stream) stays in the API server.
Replay jobs always run in process: their scans come from a file, not from a robot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from server.sessions import engine_io
from server.sessions.engine_actor import EngineSpec
from server.sessions.engine_io import Engine


@dataclass(frozen=True)
class ResumeHooks:
    """What the session manager gives a remote engine to resume after a failure.

    ``find_checkpoint()`` is the newest checkpoint of the session (None before the first);
    ``resumed(node_id, from_checkpoint)`` is told once the new actor answers.
    """

    find_checkpoint: Callable[[], Path | None]
    resumed: Callable[[str, bool], None]


class SessionBackend(Protocol):
    """Builds and loads session engines, and ends them."""

    def build(self, spec: EngineSpec, hooks: ResumeHooks) -> Engine: ...

    def load(self, spec: EngineSpec, checkpoint: Path, hooks: ResumeHooks) -> Engine: ...

    def release(self, engine: Engine) -> None: ...

    def close(self) -> None: ...


class InProcessBackend:
    """Engines in this process, each driven by its session's worker thread."""

    def build(self, spec: EngineSpec, hooks: ResumeHooks) -> Engine:
        return spec.build()

    def load(self, spec: EngineSpec, checkpoint: Path, hooks: ResumeHooks) -> Engine:
        return engine_io.load_checkpoint(spec.mode, checkpoint)

    def release(self, engine: Engine) -> None:
        return None

    def close(self) -> None:
        return None
