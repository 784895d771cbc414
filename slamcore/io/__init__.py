"""Log and trajectory files: CARMEN logs, TUM trajectories, and odometry perturbation.

ROS bags are in :mod:`slamcore.io.rosbag` and :mod:`slamcore.io.rosbag_writer` (imported on
their own: they load ``rosbags``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from slamcore.io.carmen import (
    CarmenFormatError,
    CarmenReader,
    CarmenWriter,
    LogRecord,
    log_trajectory,
    read_log,
)
from slamcore.io.tum import TumFormatError, read_tum, write_tum

__all__ = [
    "CarmenFormatError",
    "CarmenReader",
    "CarmenWriter",
    "LogRecord",
    "TumFormatError",
    "load_trajectory",
    "log_trajectory",
    "read_log",
    "read_tum",
    "write_tum",
]


def load_trajectory(path: str | Path, pose: Literal["logged", "odom"] = "logged") -> np.ndarray:
    """Read a trajectory (n, 4) ``[t, x, y, theta]`` from a TUM file or a CARMEN log.

    The format is told by the first data line: a number starts a TUM line, a message name a
    CARMEN line. For a log, ``pose`` chooses the scans' logged or odometry poses.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such trajectory file")
    if path.name.endswith(".gz"):
        return log_trajectory(path, pose)
    with path.open("r", encoding="utf-8", errors="replace") as stream:
        for text in stream:
            tokens = text.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            try:
                float(tokens[0])
            except ValueError:
                return log_trajectory(path, pose)
            return read_tum(path)
    return np.zeros((0, 4), dtype=np.float64)
