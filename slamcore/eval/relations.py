"""The relations metric of Kuemmerle et al. (2009), "On measuring the accuracy of SLAM algorithms".

A relations file holds lines ``t1 t2 x y z roll pitch yaw``: the true motion from the robot pose
at time ``t1`` to the pose at ``t2``, in the frame of the pose at ``t1`` (m, rad). For each
relation whose two ends can be matched to poses of the estimated trajectory, the error is
``delta_true^-1 (+) delta_est`` with ``delta_est = pose(t1)^-1 (+) pose(t2)``; its translation
norm (m) and the absolute value of its angle (deg) are averaged over all matched relations.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slamcore.geometry import between

__all__ = ["RelationsResult", "load_relations", "match_timestamps", "score_relations"]

STAMP_RESOLUTION_S = 1e-6
"""Relations and CARMEN logs print microseconds: stamps this close count as equal."""


@dataclass(frozen=True)
class RelationsResult:
    """Relations-metric statistics (Kuemmerle et al. 2009, table of abs. and squared errors).

    Translational errors in m (squared: m^2), rotational errors in deg (squared: deg^2).
    ``trans_errors``/``rot_errors_deg`` hold the per-relation errors of the matched relations.
    """

    n_matched: int
    n_total: int
    trans_mean: float
    trans_std: float
    trans_sq_mean: float
    trans_sq_std: float
    rot_mean_deg: float
    rot_std_deg: float
    rot_sq_mean: float
    rot_sq_std: float
    offset: float = 0.0
    tolerance: float = 0.0
    trans_errors: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    rot_errors_deg: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)


def load_relations(path: str | Path) -> np.ndarray:
    """Read a relations file into float64 (m, 5): ``[t1, t2, x, y, yaw]`` (z, roll, pitch dropped).

    Raises ``ValueError`` naming the file and line of a malformed line.
    """
    path = Path(path)
    rows: list[list[float]] = []
    with path.open("r", encoding="utf-8", errors="replace") as stream:
        for number, text in enumerate(stream, start=1):
            tokens = text.split()
            if not tokens or tokens[0].startswith("#"):
                continue
            if len(tokens) < 8:
                raise ValueError(
                    f"{path}:{number}: expected 8 fields (t1 t2 x y z roll pitch yaw), "
                    f"found {len(tokens)}"
                )
            try:
                values = [float(token) for token in tokens[:8]]
            except ValueError as exc:
                raise ValueError(f"{path}:{number}: not a number ({exc})") from None
            if not np.all(np.isfinite(values)):
                raise ValueError(f"{path}:{number}: values must be finite")
            rows.append([values[0], values[1], values[2], values[3], values[7]])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 5)


def match_timestamps(times: np.ndarray, queries: np.ndarray, tolerance: float) -> np.ndarray:
    """Index of the nearest entry of sorted ``times`` for each query, -1 if farther than tolerance.

    ``tolerance`` is in s; a tolerance below :data:`STAMP_RESOLUTION_S` counts as that.
    """
    times = np.asarray(times, dtype=np.float64)
    queries = np.asarray(queries, dtype=np.float64)
    if times.size == 0:
        return np.full(queries.shape, -1, dtype=np.int64)
    right = np.clip(np.searchsorted(times, queries), 0, times.size - 1)
    left = np.clip(right - 1, 0, times.size - 1)
    pick_left = np.abs(queries - times[left]) <= np.abs(times[right] - queries)
    nearest = np.where(pick_left, left, right)
    close = np.abs(times[nearest] - queries) <= max(tolerance, STAMP_RESOLUTION_S)
    return np.where(close, nearest, -1).astype(np.int64)


def score_relations(
    trajectory: np.ndarray,
    relations: str | Path | np.ndarray,
    offset: float = 0.0,
    tolerance: float = 0.0,
) -> RelationsResult:
    """Score a trajectory with the relations metric.

    Parameters
    ----------
    trajectory
        float64 (n, 4) ``[t, x, y, theta]`` (s, m, m, rad), any order.
    relations
        A relations file, or an array from :func:`load_relations`.
    offset
        Seconds subtracted from the relation stamps before matching (FR079: 1211.40).
    tolerance
        A relation end matches the nearest pose within this many seconds (0: exact stamps).

    Notes
    -----
    Kuemmerle et al. 2009, eq. 1 and section V: the error of relation ``(i, j)`` is
    ``delta_ij (-) delta*_ij``; mean and standard deviation of the absolute and squared
    translational (m) and rotational (deg) parts are reported. Relations whose ends have no
    pose are left out and counted in ``n_total - n_matched``.
    """
    trajectory = np.asarray(trajectory, dtype=np.float64)
    if trajectory.ndim != 2 or trajectory.shape[1] != 4:
        raise ValueError(
            f"trajectory must have shape (n, 4) [t, x, y, theta], got {trajectory.shape}"
        )
    table = load_relations(relations) if not isinstance(relations, np.ndarray) else relations
    table = np.asarray(table, dtype=np.float64).reshape(-1, 5)
    order = np.argsort(trajectory[:, 0], kind="stable")
    trajectory = trajectory[order]
    first = match_timestamps(trajectory[:, 0], table[:, 0] - offset, tolerance)
    second = match_timestamps(trajectory[:, 0], table[:, 1] - offset, tolerance)
    matched = (first >= 0) & (second >= 0)
    poses = trajectory[:, 1:4]
    estimated = between(poses[first[matched]], poses[second[matched]])
    truth = table[matched][:, 2:5]
    error = between(truth, estimated)
    trans = np.hypot(error[:, 0], error[:, 1])
    rot = np.degrees(np.abs(error[:, 2]))
    return RelationsResult(
        n_matched=int(matched.sum()),
        n_total=int(table.shape[0]),
        trans_mean=_mean(trans),
        trans_std=_std(trans),
        trans_sq_mean=_mean(trans**2),
        trans_sq_std=_std(trans**2),
        rot_mean_deg=_mean(rot),
        rot_std_deg=_std(rot),
        rot_sq_mean=_mean(rot**2),
        rot_sq_std=_std(rot**2),
        offset=float(offset),
        tolerance=float(tolerance),
        trans_errors=trans,
        rot_errors_deg=rot,
    )


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if values.size else float("nan")


def _std(values: np.ndarray) -> float:
    return float(np.std(values)) if values.size else float("nan")
