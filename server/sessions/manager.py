"""The session manager: creates, lists, checkpoints, resumes and stops robot sessions."""

from __future__ import annotations

import logging
import shutil
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from server.errors import BadInput, Conflict, NotFound, TooMany, Unavailable
from server.sessions import engine_io
from server.sessions.backend import InProcessBackend, ResumeHooks, SessionBackend
from server.sessions.engine_actor import EngineSpec
from server.sessions.engine_io import Engine
from server.sessions.publisher import Rates
from server.sessions.rate_limit import RateLimits
from server.sessions.session import Session
from server.settings import Settings
from server.storage.files import atomic_directory
from server.storage.ownership import Ownership
from server.storage.store import Store
from slamcore.grid import OccupancyGrid
from slamcore.types import LaserSpec, Pose2D

log = logging.getLogger("slam.server")

CHECKPOINT_FILE = "engine.npz"
CHECKPOINT_WAIT_S = 30.0


class SessionManager:
    """All live sessions of one server.

    Read API (thread-safe; used by the 3-D view and the stream):

    - ``list_sessions() -> list[Session]``: live sessions, oldest first.
    - ``get(session_id) -> Session`` (raises :class:`server.errors.NotFound`).
    - ``session.id``, ``session.robot_id``, ``session.mode``, ``session.status``.
    - ``session.view() -> SessionView``: a frozen snapshot with ``grid`` (OccupancyGrid or
      None), ``estimate`` (PoseEstimate or None), ``trajectory`` (n, 4), ``particle_poses``
      (N, 3), ``particle_weights`` (N,), ``scan_world`` (m, 2), ``map_version``. Calling it
      marks the session as watched, so the worker keeps publishing snapshots.

    Engine work happens only in each session's own worker thread.

    ``ownership``: this server's claims on robots in a shared index. A live (non-replay)
    session claims its robot on create and releases it when the robot's last session closes,
    so that two servers never host one robot (None = no claims).

    ``backend``: where live sessions' engines run (default: in this process); replay jobs'
    engines always run in process.
    """

    def __init__(
        self,
        settings: Settings,
        store: Store,
        metrics: Any = None,
        ownership: Ownership | None = None,
        backend: SessionBackend | None = None,
    ) -> None:
        self.settings = settings
        self.backend = backend or InProcessBackend()
        self._local = InProcessBackend()
        self.store = store
        self.metrics = metrics
        self.ownership = ownership
        self._sessions: dict[str, Session] = {}
        self._lock = threading.Lock()
        self.checkpoint_root = Path(settings.data_dir) / "checkpoints"

    # --- read API -----------------------------------------------------------------------

    def list_sessions(self) -> list[Session]:
        with self._lock:
            return sorted(self._sessions.values(), key=lambda session: session.created_at)

    def get(self, session_id: str) -> Session:
        with self._lock:
            session = self._sessions.get(session_id)
        if session is None:
            raise NotFound(f"no session {session_id!r}", "session_id")
        return session

    # --- lifecycle (blocking: call from a worker thread, not the event loop) -----------

    def _rates(self) -> Rates:
        s = self.settings
        return Rates(
            map_hz=s.stream_map_hz,
            scene_hz=s.stream_scene_hz,
            max_particles=s.stream_max_particles,
            max_trajectory=s.stream_max_trajectory,
            checkpoint_interval_s=s.checkpoint_interval_s,
        )

    def _rate_limits(self) -> RateLimits:
        s = self.settings
        return RateLimits(
            scan_hz=s.max_scan_rate_hz,
            odometry_hz=s.max_odometry_rate_hz,
            imu_hz=s.max_imu_rate_hz,
            burst_s=s.rate_burst_s,
        )

    def create(
        self,
        robot_id: str,
        mode: str = "mapping",
        config: dict[str, Any] | None = None,
        laser: LaserSpec | None = None,
        seed: int = 0,
        job_id: str | None = None,
        session_id: str | None = None,
        engine: Engine | None = None,
        persist: bool = True,
        map_grid: OccupancyGrid | None = None,
        map_id: str | None = None,
        initial_pose: Pose2D | None = None,
        exclusive: bool = True,
        owner: str | None = None,
    ) -> Session:
        """Build the engine (may compile kernels: seconds on a cold cache) and start a session.

        ``mapping`` builds a SLAM engine; ``localization`` a Monte Carlo localizer on
        ``map_grid`` (the saved map ``map_id``), starting at ``initial_pose`` (map frame) or,
        without one, by global localization. ``exclusive``: refuse a second live mapping
        session for ``robot_id``. ``owner``: the robot token whose quota the session counts
        against (``max_sessions_per_token``).

        Raises pydantic ``ValidationError`` for bad config overrides, :class:`BadInput` for a
        mode the engine cannot run, :class:`Conflict` naming ``robot_id`` when the robot already
        maps or another server hosts it, :class:`TooMany` past the token's quota,
        :class:`Unavailable` when the session limit is reached.
        """
        config = dict(config or {})
        if mode not in ("mapping", "localization"):
            raise BadInput(f"unknown mode {mode!r} (mapping or localization)", "mode")
        if mode == "localization" and engine is None and map_grid is None:
            raise BadInput("localization needs map_id: the id of a saved map", "map_id")
        with self._lock:
            self._admit(robot_id, mode, exclusive, owner)
        session_id = session_id or uuid.uuid4().hex[:12]
        if engine is None:
            spec = self._engine_spec(mode, config, laser, seed, map_grid, initial_pose)
            backend = self.backend if job_id is None else self._local
            engine = backend.build(spec, self._resume_hooks(session_id))
        session = Session(
            session_id=session_id,
            robot_id=robot_id,
            mode=mode,
            engine=engine,
            laser=laser,
            config_overrides=config,
            queue_size=self.settings.queue_size,
            rates=self._rates(),
            metrics=self.metrics,
            checkpoint=self._write_checkpoint if persist else None,
            job_id=job_id,
            seed=seed,
            owner=owner,
            memory_cap_mb=self.settings.session_memory_mb if mode == "mapping" else None,
            max_time_jump_s=self.settings.max_time_jump_s if job_id is None else None,
            rate_limits=self._rate_limits() if job_id is None else None,
            defer_updates=self.settings.defer_filter_updates and job_id is None,
            background_updates=self.settings.background_filter_updates,
            update_nice=self.settings.filter_update_nice,
        )
        session.map_id = map_id
        try:
            self._register(session, exclusive)
        except Exception:
            self.backend.release(engine)
            raise
        if persist:
            self.store.put_session(self._record(session))
        session.start()
        log.info("session %s started for robot %s (%s)", session.id, robot_id, mode)
        return session

    def _register(self, session: Session, exclusive: bool) -> None:
        with self._lock:
            if session.id in self._sessions:
                raise Conflict(f"session {session.id} is already live", "session_id")
            # Again: the engine took a while.
            self._admit(session.robot_id, session.mode, exclusive, session.owner)
            if self.ownership is not None and session.job_id is None:
                # Conflict (409) when another server hosts the robot.
                self.ownership.claim(session.robot_id)
            self._sessions[session.id] = session

    def _engine_spec(
        self,
        mode: str,
        config: dict[str, Any],
        laser: LaserSpec | None,
        seed: int,
        map_grid: OccupancyGrid | None,
        initial_pose: Pose2D | None,
    ) -> EngineSpec:
        """The engine's recipe, with its config checked here (pydantic ``ValidationError``)."""
        if mode == "localization":
            engine_io.check_localization_config(config)
            return EngineSpec(mode, config, laser, seed, map_grid, initial_pose)
        engine_config = engine_io.build_config(config, self.settings.default_particles)
        return EngineSpec(mode, engine_config, laser, seed)

    def _resume_hooks(self, session_id: str) -> ResumeHooks:
        return ResumeHooks(
            find_checkpoint=lambda: self._find_checkpoint(session_id),
            resumed=lambda node_id, from_checkpoint: self._resumed(
                session_id, node_id, from_checkpoint
            ),
        )

    def _resumed(self, session_id: str, node_id: str, from_checkpoint: bool) -> None:
        """A session's engine was lost with its node and runs again on ``node_id``."""
        with self._lock:
            session = self._sessions.get(session_id)
        if session is not None and session.status != "stopped":
            session.status = "resumed"
            source = "the last checkpoint" if from_checkpoint else "scratch (no checkpoint yet)"
            session.last_error = (
                f"engine lost with its node: resumed from {source} on {node_id[:12]}"
            )
        log.warning("session %s resumed on node %s (checkpoint: %s)", session_id, node_id[:12],
                    from_checkpoint)  # fmt: skip

    def _admit(self, robot_id: str, mode: str, exclusive: bool, owner: str | None) -> None:
        """Refuse a session over the limits (the caller holds ``self._lock``)."""
        if len(self._sessions) >= self.settings.max_sessions:
            raise Unavailable(f"session limit reached ({self.settings.max_sessions})")
        if exclusive and mode == "mapping":
            for other in self._sessions.values():
                if other.robot_id == robot_id and other.mode == "mapping":
                    raise Conflict(
                        f"robot {robot_id!r} already has a live mapping session ({other.id}): "
                        "stop it first, or set allow_concurrent",
                        "robot_id",
                    )
        quota = self.settings.max_sessions_per_token
        if owner is not None and quota is not None:
            held = sum(1 for other in self._sessions.values() if other.owner == owner)
            if held >= quota:
                raise TooMany(f"this token holds {held} live sessions, its quota ({quota})")

    def expire_idle(self) -> list[str]:
        """Checkpoint and stop live sessions idle past ``session_idle_timeout_s``; their ids.

        Blocking (waits for each checkpoint): call it from a worker thread. Replay jobs are
        exempt. An expired session keeps its checkpoint, so ``resume`` brings it back.
        """
        timeout = self.settings.session_idle_timeout_s
        if timeout <= 0:
            return []
        expired = []
        for session in self.list_sessions():
            if session.job_id is not None or session.idle_s() < timeout:
                continue
            try:
                session.call(lambda _engine, s=session: s.checkpoint_now()).result(
                    CHECKPOINT_WAIT_S
                )
            except Exception as exc:  # expire it anyway: the slot matters more
                log.warning("checkpoint of idle session %s failed: %r", session.id, exc)
            try:
                self.remove(session.id)
            except NotFound:  # stopped meanwhile by its operator
                continue
            log.info("session %s of robot %s expired after %.0f s without input",
                     session.id, session.robot_id, session.idle_s())  # fmt: skip
            if self.metrics is not None:
                self.metrics.sessions_expired.inc()
            expired.append(session.id)
        return expired

    def remove(self, session_id: str, forget: bool = False) -> Session:
        """Stop a session and drop it from the live list; ``forget`` deletes its checkpoint."""
        session = self.get(session_id)
        session.stop()
        self._backend_of(session).release(session.engine)
        with self._lock:
            self._sessions.pop(session_id, None)
            self._release_if_last(session)
        if forget:
            self.store.delete_session(session_id)
            shutil.rmtree(self.checkpoint_root / session_id, ignore_errors=True)
        return session

    def shutdown(self) -> None:
        for session in self.list_sessions():
            if session.rates.checkpoint_interval_s > 0 and session.job_id is None:
                try:
                    session.call(lambda _engine, s=session: s.checkpoint_now()).result(10)
                except Exception as exc:
                    log.warning("final checkpoint of %s failed: %r", session.id, exc)
            session.stop()
            self._backend_of(session).release(session.engine)
        with self._lock:
            self._sessions.clear()
            if self.ownership is not None:
                try:
                    self.ownership.heartbeat([])  # no robots left: drop every claim
                except Exception as exc:  # the leases run out by themselves
                    log.warning("releasing this server's robots failed: %r", exc)

    def _backend_of(self, session: Session) -> SessionBackend:
        return self.backend if session.job_id is None else self._local

    # --- robot ownership (the caller holds ``self._lock``, so claims and renewals take turns) --

    def _live_robot_ids(self) -> set[str]:
        return {s.robot_id for s in self._sessions.values() if s.job_id is None}

    def _release_if_last(self, session: Session) -> None:
        if self.ownership is None or session.job_id is not None:
            return
        if session.robot_id not in self._live_robot_ids():
            try:
                self.ownership.release(session.robot_id)
            except Exception as exc:  # the next renewal drops it, or its lease runs out
                log.warning("release of robot %s failed: %r", session.robot_id, exc)

    def renew_claims(self) -> None:
        """Renew this server's leases on its live robots (blocking: from a worker thread)."""
        if self.ownership is None:
            return
        with self._lock:
            self.ownership.heartbeat(self._live_robot_ids())

    # --- checkpoints --------------------------------------------------------------------

    def _record(self, session: Session) -> dict[str, Any]:
        return {
            "id": session.id,
            "robot_id": session.robot_id,
            "mode": session.mode,
            "created_at": session.created_at,
            "config": session.config_overrides,
            "laser": session.laser.to_dict() if session.laser else None,
            "seed": session.seed,
            "job_id": session.job_id,
            "checkpoint_at": session.checkpoint_at,
            "map_id": session.map_id,
        }

    def _write_checkpoint(self, session: Session) -> None:
        """Worker thread: engine checkpoint into a fresh folder, then swap it in atomically."""
        final = self.checkpoint_root / session.id
        staged = self.checkpoint_root / f"{session.id}.new"
        if staged.exists():
            shutil.rmtree(staged)
        with atomic_directory(staged) as folder:
            engine_io.save_checkpoint(session.engine, folder / CHECKPOINT_FILE)
        old = self.checkpoint_root / f"{session.id}.old"
        if final.exists():
            final.rename(old)
        staged.rename(final)
        shutil.rmtree(old, ignore_errors=True)
        record = self._record(session)
        record["checkpoint_at"] = time.time()
        self.store.put_session(record)

    def checkpoints(self) -> list[dict[str, Any]]:
        live = {session.id for session in self.list_sessions()}
        records = []
        for record in self.store.list_sessions():
            if record.get("job_id"):
                continue
            record["live"] = record["id"] in live
            records.append(record)
        return records

    def resume(self, session_id: str) -> Session:
        """Restart a stored session from its last checkpoint, under the same id."""
        record = self.store.get_session(session_id)
        if record is None:
            raise NotFound(f"no stored session {session_id!r}", "session_id")
        with self._lock:
            if session_id in self._sessions:
                raise Conflict(f"session {session_id} is already live", "session_id")
        path = self._find_checkpoint(session_id)
        if path is None:
            raise NotFound(f"session {session_id} has no checkpoint yet", "session_id")
        laser = LaserSpec.from_dict(record["laser"]) if record.get("laser") else None
        config = record.get("config") or {}
        seed = int(record.get("seed", 0))
        # Without the map: a localizer comes back from its checkpoint, which holds its map.
        spec = self._engine_spec(record["mode"], config, laser, seed, None, None)
        engine = self.backend.load(spec, path, self._resume_hooks(session_id))
        try:
            session = self.create(
                robot_id=record["robot_id"],
                mode=record["mode"],
                config=config,
                laser=laser,
                seed=seed,
                session_id=session_id,
                engine=engine,
                map_id=record.get("map_id"),
            )
        except Exception:
            self.backend.release(engine)  # refused: its actor must not outlive the refusal
            raise
        session.created_at = float(record["created_at"])
        session.checkpoint_at = record.get("checkpoint_at")
        return session

    def _find_checkpoint(self, session_id: str) -> Path | None:
        for folder in (session_id, f"{session_id}.old"):
            path = self.checkpoint_root / folder / CHECKPOINT_FILE
            if path.exists():
                return path
        return None
