"""Retention of replay jobs' files: trajectories and uploaded logs do not pile up forever.

A finished job keeps its folder (``jobs/<id>/``) and the upload it replayed while it is among the
newest ``count`` finished jobs and younger than ``days``; then both are deleted and the job record
(which stays, as history) is marked ``files_removed_at``. Uploads that no job names, and the
temporary files of interrupted uploads, are deleted as well.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from server.storage.files import TEMP_PREFIX
from server.storage.store import Store

log = logging.getLogger("slam.server")

FINISHED = ("done", "failed", "cancelled", "interrupted")
DAY_S = 86400.0
ORPHAN_GRACE_S = 3600.0
"""An upload no job names is left alone this long (s) while the server runs: its job may be
about to start, or it is still being written."""


@dataclass(frozen=True, slots=True)
class Retention:
    """How long finished jobs keep their files: ``days`` (0 = any age), ``count`` (None = any)."""

    days: float = 0.0
    count: int | None = None


def sweep_job_files(
    store: Store, jobs_root: Path, uploads: Path | None, retention: Retention, startup: bool
) -> int:
    """Delete what ``retention`` no longer keeps; return how many jobs and files went.

    At ``startup`` every upload no job names goes (nothing is being uploaded then); later only
    those older than :data:`ORPHAN_GRACE_S`. Blocking: call it from a worker thread.
    """
    now = time.time()
    removed = 0
    records = store.list_jobs()  # newest first
    finished = [record for record in records if record["status"] in FINISHED]
    for index, record in enumerate(finished):
        age = now - (record.get("finished_at") or record["created_at"])
        too_old = retention.days > 0 and age > retention.days * DAY_S
        too_many = retention.count is not None and index >= retention.count
        if record.get("files_removed_at") or not (too_old or too_many):
            continue
        shutil.rmtree(jobs_root / record["id"], ignore_errors=True)
        if record.get("upload") and uploads is not None:
            (uploads / record["upload"]).unlink(missing_ok=True)
        record["files_removed_at"] = now
        store.put_job(record)
        removed += 1
    if uploads is None or not uploads.is_dir():
        return removed
    needed = {r["upload"] for r in records if r.get("upload") and not r.get("files_removed_at")}
    for item in uploads.iterdir():
        if item.name in needed or not item.is_file():
            continue
        with contextlib.suppress(FileNotFoundError):
            if startup or now - item.stat().st_mtime > ORPHAN_GRACE_S:
                item.unlink()
                removed += 1
                kind = "partial" if item.name.startswith(TEMP_PREFIX) else "orphan"
                log.info("removed %s upload %s", kind, item.name)
    return removed
