"""CARMEN log format: message names, laser geometry, no-return convention and errors.

Shared by the reader (:mod:`slamcore.io.carmen`) and the writer (:mod:`slamcore.io.carmen_writer`);
the formats and conventions are described in :mod:`slamcore.io.carmen`.
"""

from __future__ import annotations

import gzip
import math
from pathlib import Path
from typing import IO

__all__ = [
    "CarmenFormatError",
    "LASER_SENSORS",
    "OLD_STYLE_LASERS",
    "RAW_LASERS",
    "SICK_NO_RETURN_M",
    "flaser_geometry",
    "open_log_text",
]

SICK_NO_RETURN_M = 81.83
"""Default FLASER ``range_max`` (m): SICK LMS cm-mode error / no-return codes start at 8183."""

OLD_STYLE_LASERS = ("FLASER", "RLASER")
RAW_LASERS = tuple(f"RAWLASER{k}" for k in range(1, 5))
LASER_SENSORS = (*OLD_STYLE_LASERS, "ROBOTLASER1", *RAW_LASERS)


class CarmenFormatError(ValueError):
    """A malformed line in a CARMEN log; the message reads ``file:line: what was wrong``."""

    def __init__(self, path: str | Path, line: int, reason: str) -> None:
        self.path = str(path)
        self.line = line
        self.reason = reason
        super().__init__(f"{path}:{line}: {reason}")


def flaser_geometry(n_beams: int) -> tuple[float, float]:
    """Return ``(angle_min, angle_increment)`` in rad of a FLASER/RLASER line with ``n_beams``.

    Notes
    -----
    Follows CARMEN's ``carmen_laser_guess_angle_increment``: 1 deg for 180/181 beams, 0.5 deg
    for 360/361 beams, 0.25 deg for 400/401 beams, else 180 deg spread with both ends included.
    """
    if n_beams in (180, 181):
        increment = math.pi / 180.0
    elif n_beams in (360, 361):
        increment = math.pi / 360.0
    elif n_beams in (400, 401):
        increment = math.pi / 720.0
    else:
        increment = math.pi / max(n_beams - 1, 1)
    return -math.pi / 2.0, increment


def open_log_text(path: Path) -> IO[str]:
    """Open a log as text, gunzipping it when its content is gzip (whatever its name)."""
    with path.open("rb") as raw:
        magic = raw.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return path.open("r", encoding="utf-8", errors="replace")
