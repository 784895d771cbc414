"""CARMEN log format: message names, laser geometry, no-return convention and errors.

Shared by the reader (:mod:`slamcore.io.carmen`) and the writer (:mod:`slamcore.io.carmen_writer`);
the formats and conventions are described in :mod:`slamcore.io.carmen`.
"""

from __future__ import annotations

import gzip
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, BinaryIO

__all__ = [
    "CarmenFormatError",
    "LASER_SENSORS",
    "LogLimits",
    "LogTooLarge",
    "MAX_LINE_BYTES",
    "OLD_STYLE_LASERS",
    "RAW_LASERS",
    "SICK_NO_RETURN_M",
    "flaser_geometry",
    "log_lines",
    "log_text_lines",
    "open_log_text",
]

SICK_NO_RETURN_M = 81.83
"""Default FLASER ``range_max`` (m): SICK LMS cm-mode error / no-return codes start at 8183."""

OLD_STYLE_LASERS = ("FLASER", "RLASER")
RAW_LASERS = tuple(f"RAWLASER{k}" for k in range(1, 5))
LASER_SENSORS = (*OLD_STYLE_LASERS, "ROBOTLASER1", *RAW_LASERS)

MAX_LINE_BYTES = 1 << 20
"""Longest line (bytes) a log may have: a 16384-beam ROBOTLASER1 line with remissions is about
300 KB, so anything longer is not a log (a gzip bomb without newlines, a binary file)."""


class CarmenFormatError(ValueError):
    """A malformed line in a CARMEN log; the message reads ``file:line: what was wrong``."""

    def __init__(self, path: str | Path, line: int, reason: str) -> None:
        self.path = str(path)
        self.line = line
        self.reason = reason
        super().__init__(f"{path}:{line}: {reason}")


class LogTooLarge(CarmenFormatError):
    """The log inflates past :attr:`LogLimits.max_bytes` (``line`` is where it crossed)."""


@dataclass(frozen=True, slots=True)
class LogLimits:
    """What a reader takes from one log: decompressed bytes in all and bytes per line.

    Lines are read at most ``max_line_bytes`` at a time, so memory stays bounded whatever the
    file holds; ``max_bytes`` (None = no limit) bounds the work a small gzip file can cause.
    """

    max_bytes: int | None = None
    max_line_bytes: int = MAX_LINE_BYTES


def _open_binary(path: Path) -> BinaryIO:
    with path.open("rb") as raw:
        magic = raw.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rb")
    return path.open("rb")


def log_lines(path: str | Path, limits: LogLimits = LogLimits()) -> Iterator[bytes]:
    """Yield the raw lines of a log (plain or gzip), each with its newline, within ``limits``.

    Raises :class:`CarmenFormatError` naming the line that is longer than
    ``limits.max_line_bytes``, :class:`LogTooLarge` when the decompressed text passes
    ``limits.max_bytes``, and ``EOFError`` / ``gzip.BadGzipFile`` for a broken gzip stream.
    """
    path = Path(path)
    total = 0
    with _open_binary(path) as stream:
        number = 0
        while line := stream.readline(limits.max_line_bytes + 1):
            number += 1
            total += len(line)
            if limits.max_bytes is not None and total > limits.max_bytes:
                raise LogTooLarge(
                    path, number, f"the log inflates past {limits.max_bytes} bytes (max_bytes)"
                )
            if len(line) > limits.max_line_bytes and not line.endswith(b"\n"):
                raise CarmenFormatError(
                    path, number, f"line longer than {limits.max_line_bytes} bytes (max_line_bytes)"
                )
            yield line


def log_text_lines(path: str | Path, limits: LogLimits = LogLimits()) -> Iterator[str]:
    """:func:`log_lines` decoded as UTF-8 (undecodable bytes replaced)."""
    for line in log_lines(path, limits):
        yield line.decode("utf-8", errors="replace")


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
