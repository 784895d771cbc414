"""TUM trajectory files: one pose per line, ``timestamp x y z qx qy qz qw``.

In memory a planar trajectory is a float64 array of shape (n, 4): ``[t (s), x (m), y (m),
theta (rad)]``. Reading takes ``theta`` as the yaw of the quaternion (z is ignored); writing puts
z = 0 and a pure-yaw quaternion. Lines starting with ``#`` are comments.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["TumFormatError", "read_tum", "write_tum", "yaw_to_quaternion", "quaternion_to_yaw"]


class TumFormatError(ValueError):
    """A malformed line in a TUM file; the message reads ``file:line: what was wrong``."""

    def __init__(self, path: str | Path, line: int, reason: str) -> None:
        self.path = str(path)
        self.line = line
        super().__init__(f"{path}:{line}: {reason}")


def quaternion_to_yaw(qx: np.ndarray, qy: np.ndarray, qz: np.ndarray, qw: np.ndarray) -> np.ndarray:
    """Yaw (rad, CCW about z) of quaternions given as ``x, y, z, w`` arrays (any length > 0)."""
    return np.arctan2(2.0 * (qw * qz + qx * qy), qw * qw + qx * qx - qy * qy - qz * qz)


def yaw_to_quaternion(theta: np.ndarray) -> np.ndarray:
    """Pure-yaw quaternions ``(qx, qy, qz, qw)`` of headings ``theta`` (rad), shape (n, 4)."""
    theta = np.asarray(theta, dtype=np.float64)
    out = np.zeros((*theta.shape, 4), dtype=np.float64)
    out[..., 2] = np.sin(theta / 2.0)
    out[..., 3] = np.cos(theta / 2.0)
    return out


def read_tum(path: str | Path) -> np.ndarray:
    """Read a TUM file into a float64 (n, 4) array ``[t, x, y, theta]`` (rows in file order).

    Raises :class:`TumFormatError` for a line without 8 numbers, a non-finite value or a
    quaternion of zero length.
    """
    path = Path(path)
    rows: list[list[float]] = []
    with path.open("r", encoding="utf-8", errors="replace") as stream:
        for number, text in enumerate(stream, start=1):
            tokens = text.replace(",", " ").split()
            if not tokens or tokens[0].startswith("#"):
                continue
            if len(tokens) != 8:
                raise TumFormatError(
                    path, number, f"expected 8 fields (t x y z qx qy qz qw), found {len(tokens)}"
                )
            try:
                values = [float(token) for token in tokens]
            except ValueError as exc:
                raise TumFormatError(path, number, f"not a number ({exc})") from None
            if not all(math.isfinite(value) for value in values):
                raise TumFormatError(path, number, "values must be finite")
            if math.hypot(*values[4:8]) < 1e-9:
                raise TumFormatError(path, number, "quaternion has zero length")
            rows.append(values)
    if not rows:
        return np.zeros((0, 4), dtype=np.float64)
    data = np.asarray(rows, dtype=np.float64)
    theta = quaternion_to_yaw(data[:, 4], data[:, 5], data[:, 6], data[:, 7])
    return np.column_stack((data[:, 0], data[:, 1], data[:, 2], theta))


def write_tum(path: str | Path, trajectory: np.ndarray, comments: Iterable[str] = ()) -> None:
    """Write a (n, 4) ``[t, x, y, theta]`` trajectory as a TUM file (z = 0, yaw quaternion).

    Numbers are written with the shortest text that reads back as the same float64.
    """
    trajectory = np.asarray(trajectory, dtype=np.float64)
    if trajectory.ndim != 2 or trajectory.shape[1] != 4:
        raise ValueError(
            f"trajectory must have shape (n, 4) [t, x, y, theta], got {trajectory.shape}"
        )
    if not np.all(np.isfinite(trajectory)):
        raise ValueError("trajectory contains non-finite values")
    quaternions = yaw_to_quaternion(trajectory[:, 3])
    with Path(path).open("w", encoding="utf-8") as stream:
        for comment in comments:
            stream.write(f"# {comment}\n")
        for row, q in zip(trajectory, quaternions, strict=True):
            t, x, y, _ = (repr(float(v)) for v in row)
            qx, qy, qz, qw = (repr(float(v)) for v in q)
            stream.write(f"{t} {x} {y} 0.0 {qx} {qy} {qz} {qw}\n")
