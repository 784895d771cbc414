"""Locate the shared CARMEN datasets: ``$SLAM_DATASETS`` or ``../shared/datasets``."""

from __future__ import annotations

import os
from pathlib import Path

_REPO_ROOT = Path(__file__).resolve().parent.parent


def datasets_dir() -> Path | None:
    """Return the datasets folder if it exists, else ``None``."""
    candidates = []
    if os.environ.get("SLAM_DATASETS"):
        candidates.append(Path(os.environ["SLAM_DATASETS"]))
    candidates += [
        _REPO_ROOT.parent / "shared" / "datasets",
        Path.cwd().parent / "shared" / "datasets",
    ]
    for candidate in candidates:
        if candidate.is_dir():
            return candidate.resolve()
    return None


def dataset_file(relative: str) -> Path | None:
    """Return ``datasets_dir() / relative`` if it exists, else ``None``."""
    root = datasets_dir()
    if root is None:
        return None
    path = root / relative
    return path if path.exists() else None
