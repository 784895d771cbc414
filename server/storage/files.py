"""Crash-safe files: write to a temporary name, fsync, rename; and safe names under a root.

A crash at any point leaves either the old file or the complete new one, never half a file.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

TEMP_PREFIX = ".tmp-"
SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temp file in the same folder, fsync, rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = path.with_name(f"{TEMP_PREFIX}{uuid.uuid4().hex}-{path.name}")
    try:
        with open(temp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            temp.unlink()
    _fsync_dir(path.parent)


@contextlib.contextmanager
def atomic_directory(final: Path) -> Iterator[Path]:
    """Yield a temporary folder; on success fsync its files and rename it to ``final``.

    ``final`` must not exist. On an exception the temporary folder is removed.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    temp = final.with_name(f"{TEMP_PREFIX}{uuid.uuid4().hex}-{final.name}")
    temp.mkdir()
    try:
        yield temp
        for item in temp.rglob("*"):
            if item.is_file():
                with open(item, "rb") as handle:
                    os.fsync(handle.fileno())
        _fsync_dir(temp)
        os.rename(temp, final)
        _fsync_dir(final.parent)
    finally:
        if temp.exists():
            shutil.rmtree(temp, ignore_errors=True)


def remove_temporaries(root: Path, older_than_s: float = 0.0) -> int:
    """Delete leftovers of interrupted atomic writes under ``root``; return how many.

    ``older_than_s``: only those last modified that long ago (s); younger ones may be writes in
    flight by another server sharing the folder.
    """
    root = Path(root)
    if not root.exists():
        return 0
    count = 0
    now = time.time()
    for item in list(root.rglob(f"{TEMP_PREFIX}*")):
        if older_than_s > 0 and _age_s(item, now) < older_than_s:
            continue
        if item.is_dir():
            shutil.rmtree(item, ignore_errors=True)
        else:
            with contextlib.suppress(FileNotFoundError):
                item.unlink()
        count += 1
    return count


def _age_s(path: Path, now: float) -> float:
    """Seconds since ``path`` was last modified (infinite when it is gone)."""
    try:
        return now - path.stat().st_mtime
    except FileNotFoundError:
        return float("inf")


def resolve_under(root: Path, relative: str) -> Path:
    """Resolve a user-given relative path inside ``root``; ``ValueError`` if it leaves ``root``.

    Absolute paths, ``..`` parts, NUL bytes, hidden parts and symlinks out of ``root`` are refused.
    """
    if not relative or "\x00" in relative or "\\" in relative:
        raise ValueError("invalid path")
    candidate = Path(relative)
    if candidate.is_absolute() or any(part in ("..", "") for part in candidate.parts):
        raise ValueError("path must be relative to the logs folder, without '..'")
    if any(part.startswith(".") for part in candidate.parts):
        raise ValueError("hidden paths are not allowed")
    root = Path(root).resolve()
    resolved = (root / candidate).resolve()
    if not is_inside(root, resolved):
        raise ValueError("path leaves the logs folder")
    return resolved


def is_inside(root: Path, path: Path) -> bool:
    """Whether ``path``, with its symlinks followed, lies in the folder ``root`` (resolved)."""
    resolved = Path(path).resolve()
    return resolved == root or root in resolved.parents


def check_name(name: str) -> str:
    """Validate a user-chosen file name (maps, uploads): letters, digits, ``_ . -``, no ``..``."""
    if not SAFE_NAME.match(name) or ".." in name:
        raise ValueError("name must be 1-64 of A-Z a-z 0-9 _ . - and start with a letter or digit")
    return name
