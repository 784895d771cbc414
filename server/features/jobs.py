"""Replay jobs: feed a CARMEN log through a live session at real time, a factor, or full speed.

A job is a session (watchable on the stream) fed by a runner thread. Replays never drop scans:
the runner waits for room in the session queue. Records are kept in SQLite; on restart a job that
was running is marked ``interrupted``. Every phase (waiting for a slot, counting the scans,
feeding, waiting for the engine) watches the job's cancel flag.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
import zlib
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from server.errors import BadInput, Conflict, NotFound, ServiceError, TooLarge, Unprocessable
from server.features.retention import FINISHED, Retention, sweep_job_files
from server.sessions import engine_io
from server.sessions.manager import SessionManager
from server.storage.files import atomic_write_bytes
from server.storage.maps import MapStore, write_tum
from server.storage.store import Store
from slamcore.eval import ate, score_relations
from slamcore.io.bags import BagFormatError, is_bag
from slamcore.io.carmen_format import CarmenFormatError, LogLimits, LogTooLarge, log_lines
from slamcore.io.tum import read_tum

log = logging.getLogger("slam.server")

PERSIST_EVERY_S = 2.0
FINAL_WAIT_S = 600.0
MAX_REPORTED_SKIPS = 10
CANCEL_POLL_S = 0.2
"""How often (s) a job waiting on something else looks at its cancel flag."""


class JobCancelled(Exception):
    """Raised inside a job's runner when its cancel flag is set."""


def _check(cancel: threading.Event) -> None:
    if cancel.is_set():
        raise JobCancelled


def _wait_result(future, cancel: threading.Event, timeout: float) -> Any:
    """``future.result(timeout)``, giving up early when the job is cancelled."""
    deadline = time.monotonic() + timeout
    while True:
        _check(cancel)
        try:
            return future.result(min(CANCEL_POLL_S, max(deadline - time.monotonic(), 0.0)))
        except TimeoutError:
            if time.monotonic() >= deadline:
                raise


class JobManager:
    def __init__(
        self,
        store: Store,
        sessions: SessionManager,
        maps: MapStore,
        root: Path,
        max_running: int,
        limits: LogLimits = LogLimits(),
        uploads: Path | None = None,
        retention: Retention = Retention(),
        server_id: str | None = None,
    ) -> None:
        self.store = store
        self.server_id = server_id
        """The server running these jobs: on a shared index, it reconciles only its own."""
        self.uploads = uploads
        """Folder of uploaded logs; each belongs to the job that names it in ``upload``."""
        self.retention = retention
        self.limits = limits
        """Decompressed size and line length of the logs a job reads."""
        self.sessions = sessions
        self.maps = maps
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._slots = threading.Semaphore(max_running)
        self._live: dict[str, dict[str, Any]] = {}
        self._cancel: dict[str, threading.Event] = {}
        self._threads: dict[str, threading.Thread] = {}
        self._lock = threading.Lock()
        self._stopping = False
        self.metrics = None

    def reconcile(self) -> None:
        """After a restart, jobs that were queued or running cannot continue: mark them.

        On a shared index (Postgres), only this server's: another's may still be running.
        """
        for record in self.store.list_jobs():
            theirs = record.get("server_id") not in (None, self.server_id)
            if self.store.shared and theirs:
                continue
            if record["status"] not in FINISHED:
                record["status"] = "interrupted"
                record["error"] = "the server stopped while the job was running"
                record["finished_at"] = record.get("finished_at") or time.time()
                self.store.put_job(record)

    def submit(
        self,
        log_path: Path,
        log_name: str,
        config: dict[str, Any],
        speed: str | float,
        seed: int = 0,
        ground_truth: Path | None = None,
        max_scans: int | None = None,
        truth_options: dict[str, float] | None = None,
        upload: bool = False,
        localization: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Queue a replay of ``log_path``; ``upload``: the file is an upload this job owns.

        ``localization``: ``{"mode": "localization", "map_grid", "map_id", "initial_pose"}``
        replays the log through a localizer on that map instead of mapping (empty: mapping).
        """
        job_id = uuid.uuid4().hex[:12]
        record = {
            "id": job_id,
            "status": "queued",
            "log": log_name,
            "speed": str(speed),
            "created_at": time.time(),
            "started_at": None,
            "finished_at": None,
            "progress": 0.0,
            "scans_total": 0,
            "scans_done": 0,
            "scans_per_s": 0.0,
            "eta_s": None,
            "session_id": None,
            "result": None,
            "error": None,
            "config": config,
            "upload": log_path.name if upload else None,
            "mode": (localization or {}).get("mode", "mapping"),
            "map_id": (localization or {}).get("map_id"),
            "server_id": self.server_id,
        }
        self.store.put_job(record)
        cancel = threading.Event()
        with self._lock:
            self._live[job_id] = record
            self._cancel[job_id] = cancel
        truth = (ground_truth, truth_options or {})
        target = dict(localization or {})
        args = (record, log_path, config, speed, seed, truth, max_scans, cancel, target)
        thread = threading.Thread(target=self._run, args=args, name=f"job-{job_id}", daemon=True)
        self._threads[job_id] = thread
        thread.start()
        return dict(record)

    def get(self, job_id: str) -> dict[str, Any]:
        with self._lock:
            live = self._live.get(job_id)
            if live is not None:
                return dict(live)
        record = self.store.get_job(job_id)
        if record is None:
            raise NotFound(f"no job {job_id!r}", "job_id")
        return record

    def list(self) -> list[dict[str, Any]]:
        records = self.store.list_jobs()
        with self._lock:
            return [dict(self._live.get(r["id"], r)) for r in records]

    def cancel(self, job_id: str) -> dict[str, Any]:
        record = self.get(job_id)
        if record["status"] in FINISHED:
            raise Conflict(f"job {job_id} is already {record['status']}", "job_id")
        self._cancel[job_id].set()
        return self.get(job_id)

    def wait(self, job_id: str, timeout: float | None = None) -> None:
        thread = self._threads.get(job_id)
        if thread is not None:
            thread.join(timeout)

    def shutdown(self) -> None:
        self._stopping = True
        for event in list(self._cancel.values()):
            event.set()
        for thread in list(self._threads.values()):
            thread.join(10)

    # --- runner thread ------------------------------------------------------------------

    def _update(self, record: dict[str, Any], persist: bool = False, **changes: Any) -> None:
        with self._lock:
            record.update(changes)
        if persist:
            self.store.put_job(dict(record))

    def sweep(self, startup: bool = False) -> int:
        """Apply the retention policy to finished jobs' files and uploads (see ``retention``)."""
        return sweep_job_files(self.store, self.root, self.uploads, self.retention, startup)

    def check_log(self, path: Path) -> None:
        """Read a log's lines within the limits: :class:`TooLarge` or :class:`Unprocessable`.

        Blocking (reads the whole file): call it from a worker thread. A ROS bag is opened
        instead and must hold the laser topic (the error lists what it holds).
        """
        if is_bag(path):
            try:
                engine_io.laser_spec_from_log(path)
            except (BagFormatError, OSError) as exc:
                raise Unprocessable(f"not a usable ROS bag: {exc}", "file") from None
            return
        try:
            for _ in log_lines(path, self.limits):
                pass
        except LogTooLarge as exc:
            raise TooLarge(f"line {exc.line}: {exc.reason}", "file") from None
        except CarmenFormatError as exc:
            raise Unprocessable(f"line {exc.line}: {exc.reason}", "file") from None
        except (OSError, EOFError, zlib.error) as exc:  # BadGzipFile is an OSError
            raise Unprocessable(f"not a readable log: {exc}", "file") from None

    def _run(
        self, record, log_path, config, speed, seed, ground_truth, max_scans, cancel, target
    ) -> None:
        try:
            while not self._slots.acquire(timeout=CANCEL_POLL_S):
                _check(cancel)
            try:
                self._replay(
                    record, log_path, config, speed, seed, ground_truth, max_scans, cancel, target
                )
            finally:
                self._slots.release()
        except JobCancelled:
            status = "interrupted" if self._stopping else "cancelled"
            self._update(record, persist=True, status=status, finished_at=time.time())
        except Exception as exc:
            log.exception("job %s failed", record["id"])
            self._update(
                record, persist=True, status="failed", error=str(exc) or repr(exc),
                finished_at=time.time(),
            )  # fmt: skip
        finally:
            if self.metrics is not None:
                self.metrics.jobs.labels(record["status"]).inc()
            with self._lock:
                self._live.pop(record["id"], None)

    def _replay(
        self, record, log_path, config, speed, seed, ground_truth, max_scans, cancel, target
    ):
        records = partial(engine_io.log_records, log_path, lenient=True, limits=self.limits)
        total = _count_scans(records(), max_scans, cancel)
        if total == 0:
            raise BadInput("the log has no laser scans", "log")
        laser = engine_io.laser_spec_from_log(log_path, lenient=True, limits=self.limits)
        _check(cancel)
        session = self.sessions.create(
            robot_id=f"replay-{record['id']}", config=config, seed=seed, job_id=record["id"],
            persist=False, laser=laser, **target,
        )  # fmt: skip
        started = time.time()
        self._update(
            record, persist=True, status="running", started_at=started, scans_total=total,
            session_id=session.id,
        )  # fmt: skip
        factor = None if speed == "max" else (1.0 if speed == "realtime" else float(speed))
        try:
            done = self._feed(record, records(), session, factor, total, started, cancel)
            if target:
                exported = session.call(engine_io.export_localization)
                trajectory, scores, relocalizations = _wait_result(exported, cancel, FINAL_WAIT_S)
            else:
                exported = session.call(engine_io.export_grid_and_trajectory)
                grid, trajectory = _wait_result(exported, cancel, FINAL_WAIT_S)
        finally:
            self.sessions.remove(session.id)
        if target:
            result = self._localization_results(
                record, trajectory, scores, relocalizations, ground_truth
            )
        else:
            result = self._results(record, grid, trajectory, ground_truth)
        elapsed = max(time.time() - started, 1e-9)
        self._update(
            record, persist=True, status="done", progress=100.0, scans_done=done,
            scans_per_s=done / elapsed, eta_s=0.0, finished_at=time.time(), result=result,
        )  # fmt: skip

    def _feed(self, record, records, session, factor, total, started, cancel) -> int:
        done = skipped = 0
        first_stamp = None
        wall_start = time.monotonic()
        last_persist = 0.0
        for kind, message in records:
            _check(cancel)
            if done >= total:
                break
            if factor is not None:
                if first_stamp is None:
                    first_stamp = message.timestamp
                due = wall_start + (message.timestamp - first_stamp) / factor
                delay = due - time.monotonic()
                if delay > 0:
                    cancel.wait(delay)
            if kind == "scan":
                done += 1
            try:
                session.submit(message, block=True)
            except ServiceError as exc:  # one bad record in a log does not end the replay
                skipped += 1
                if skipped <= MAX_REPORTED_SKIPS:
                    log.warning("job %s: skipped %s message: %s", record["id"], kind, exc)
            processed = session.scans_processed
            now = time.monotonic()
            elapsed = max(time.time() - started, 1e-9)
            rate = processed / elapsed
            eta = (total - processed) / rate if rate > 0 else None
            persist = now - last_persist > PERSIST_EVERY_S
            if persist:
                last_persist = now
            self._update(
                record, persist=persist, scans_done=processed, progress=100.0 * processed / total,
                scans_per_s=rate, eta_s=eta,
            )  # fmt: skip
        _wait_result(session.call(lambda engine: None), cancel, FINAL_WAIT_S)
        return session.scans_processed

    def _write_trajectory(self, record, trajectory) -> None:
        folder = self.root / record["id"]
        folder.mkdir(parents=True, exist_ok=True)
        staged = folder / ".tmp-trajectory.tum"
        write_tum(staged, trajectory)
        atomic_write_bytes(folder / "trajectory.tum", staged.read_bytes())
        staged.unlink()

    def _evaluate(self, trajectory, ground_truth) -> dict[str, Any] | None:
        truth_path, truth_options = ground_truth
        if truth_path is None:
            return None
        try:
            return evaluate(trajectory, truth_path, **truth_options)
        except Exception as exc:  # a bad ground-truth file must not lose the result
            return {"error": f"evaluation failed: {exc}"}

    def _localization_results(
        self, record, trajectory, scores, relocalizations, ground_truth
    ) -> dict[str, Any]:
        self._write_trajectory(record, trajectory)
        return {
            "map_id": record["map_id"],
            "trajectory": f"/api/v1/jobs/{record['id']}/trajectory",
            "metrics": self._evaluate(trajectory, ground_truth),
            "localization": engine_io.score_summary(scores) | {"relocalizations": relocalizations},
        }

    def _results(self, record, grid, trajectory, ground_truth) -> dict[str, Any]:
        self._write_trajectory(record, trajectory)
        meta = self.maps.save_grid(
            f"job-{record['id']}",
            grid,
            trajectory,
            source="job",
            source_session=record["session_id"],
        )
        metrics = self._evaluate(trajectory, ground_truth)
        return {"map_id": meta["id"], "trajectory": f"/api/v1/jobs/{record['id']}/trajectory",
                "metrics": metrics}  # fmt: skip

    def trajectory_path(self, job_id: str) -> Path:
        self.get(job_id)
        path = self.root / job_id / "trajectory.tum"
        if self.get(job_id).get("files_removed_at"):
            raise NotFound(f"job {job_id}'s files were removed (job_retention_*)", "job_id")
        if not path.exists():
            raise NotFound(f"job {job_id} has no trajectory yet", "job_id")
        return path


def _count_scans(records, max_scans: int | None, cancel: threading.Event) -> int:
    """The scans a replay will feed: those of the log, up to ``max_scans``; cancellable."""
    total = 0
    for kind, _ in records:
        _check(cancel)
        if kind == "scan":
            total += 1
            if max_scans is not None and total >= max_scans:
                break
    return total


def evaluate(
    trajectory: np.ndarray, ground_truth: Path, offset: float = 0.0, tolerance: float = 0.0
) -> dict[str, Any]:
    """Score a trajectory (n, 4) against a relations file (Kuemmerle 2009) or a TUM trajectory.

    A ``.relations`` file gives the relations metric (``offset`` s subtracted from its stamps,
    ends matched within ``tolerance`` s); anything else is read as TUM and gives the ATE.
    """
    if ground_truth.suffix == ".relations":
        result = score_relations(trajectory, ground_truth, offset=offset, tolerance=tolerance)
        values = {
            "metric": "relations",
            "n_matched": result.n_matched,
            "n_total": result.n_total,
            "trans_mean_m": result.trans_mean,
            "trans_std_m": result.trans_std,
            "rot_mean_deg": result.rot_mean_deg,
            "rot_std_deg": result.rot_std_deg,
        }
    else:
        stats = ate(trajectory, read_tum(ground_truth))
        values = {
            "metric": "ate",
            "n_matched": stats.n_matched,
            "trans_rmse_m": stats.translation.rmse,
            "trans_mean_m": stats.translation.mean,
            "rot_rmse_deg": stats.rotation_deg.rmse,
        }
    return {
        key: engine_io.finite_or_none(v) if isinstance(v, float) else v for key, v in values.items()
    }
