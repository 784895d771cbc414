"""Absolute trajectory error (ATE) and relative pose error (RPE) with evo's statistics.

Trajectories are float64 (n, 4) arrays ``[t (s), x (m), y (m), theta (rad)]``. The estimate is
associated with the ground truth by nearest timestamp, optionally aligned with the SE(2)
transform that minimises the squared position error (Umeyama 1991 / Horn 1987, without scale,
closed form in 2-D), and the per-pose errors are summarised as evo does: max, mean, median,
min, rmse, sse, std.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slamcore.eval.relations import match_timestamps
from slamcore.geometry import between, compose
from slamcore.types import Pose2D

__all__ = ["ErrorStats", "TrajectoryStats", "associate", "align_se2", "ate", "rpe"]


@dataclass(frozen=True)
class ErrorStats:
    """evo's statistics of a set of non-negative errors (same unit as the errors)."""

    n: int
    max: float
    mean: float
    median: float
    min: float
    rmse: float
    sse: float
    std: float

    @classmethod
    def of(cls, errors: np.ndarray) -> ErrorStats:
        errors = np.asarray(errors, dtype=np.float64)
        if errors.size == 0:
            nan = float("nan")
            return cls(0, nan, nan, nan, nan, nan, 0.0, nan)
        sse = float(np.sum(errors**2))
        return cls(
            n=int(errors.size),
            max=float(np.max(errors)),
            mean=float(np.mean(errors)),
            median=float(np.median(errors)),
            min=float(np.min(errors)),
            rmse=math.sqrt(sse / errors.size),
            sse=sse,
            std=float(np.std(errors)),
        )

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in ("max", "mean", "median", "min", "rmse", "sse", "std")}


@dataclass(frozen=True)
class TrajectoryStats:
    """ATE or RPE of a trajectory: translation errors (m) and rotation errors (deg).

    ``max``, ``mean``, ... ``std`` read the translation statistics. ``alignment`` is the SE(2)
    transform applied to the estimate (None without alignment). ``n_matched`` poses (ATE) or
    pose pairs (RPE) were compared, out of ``n_estimate`` estimated poses.
    """

    metric: str
    translation: ErrorStats
    rotation_deg: ErrorStats
    n_matched: int
    n_estimate: int
    n_reference: int
    alignment: Pose2D | None = None
    delta: int | None = None
    trans_errors: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    @property
    def max(self) -> float:
        return self.translation.max

    @property
    def mean(self) -> float:
        return self.translation.mean

    @property
    def median(self) -> float:
        return self.translation.median

    @property
    def min(self) -> float:
        return self.translation.min

    @property
    def rmse(self) -> float:
        return self.translation.rmse

    @property
    def sse(self) -> float:
        return self.translation.sse

    @property
    def std(self) -> float:
        return self.translation.std


def _check(name: str, trajectory: np.ndarray) -> np.ndarray:
    trajectory = np.asarray(trajectory, dtype=np.float64)
    if trajectory.ndim != 2 or trajectory.shape[1] != 4:
        raise ValueError(f"{name} must have shape (n, 4) [t, x, y, theta], got {trajectory.shape}")
    if not np.all(np.isfinite(trajectory)):
        raise ValueError(f"{name} contains non-finite values")
    return trajectory[np.argsort(trajectory[:, 0], kind="stable")]


def associate(
    estimate: np.ndarray, reference: np.ndarray, max_dt: float = 0.02
) -> tuple[np.ndarray, np.ndarray]:
    """Pair each estimated pose with the reference pose nearest in time (within ``max_dt`` s).

    Both arrays must be sorted by time. Each reference pose is used at most once (the closest
    estimate keeps it). Returns index arrays ``(i_estimate, i_reference)`` in time order.
    """
    nearest = match_timestamps(reference[:, 0], estimate[:, 0], max_dt)
    i_est = np.flatnonzero(nearest >= 0)
    i_ref = nearest[i_est]
    if i_est.size == 0:
        return i_est, i_ref
    dt = np.abs(estimate[i_est, 0] - reference[i_ref, 0])
    order = np.lexsort((dt, i_ref))
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = i_ref[order][1:] != i_ref[order][:-1]
    chosen = np.sort(order[keep])
    return i_est[chosen], i_ref[chosen]


def align_se2(source_xy: np.ndarray, target_xy: np.ndarray) -> Pose2D:
    """The rigid 2-D transform ``T`` minimising ``sum |T(source) - target|^2``.

    Notes
    -----
    Umeyama (1991) without scale, which in 2-D has the closed form
    ``theta = atan2(sum(s_x t_y - s_y t_x), sum(s_x t_x + s_y t_y))`` over centred points and
    ``t = mean(target) - R(theta) mean(source)``. Needs at least one point; with one point the
    rotation is zero.
    """
    source_xy = np.asarray(source_xy, dtype=np.float64)
    target_xy = np.asarray(target_xy, dtype=np.float64)
    if source_xy.shape != target_xy.shape or source_xy.ndim != 2 or source_xy.shape[1] != 2:
        raise ValueError("source and target must both have shape (m, 2)")
    if source_xy.shape[0] == 0:
        raise ValueError("alignment needs at least one pair of points")
    mean_s = source_xy.mean(axis=0)
    mean_t = target_xy.mean(axis=0)
    s = source_xy - mean_s
    t = target_xy - mean_t
    cross = float(np.sum(s[:, 0] * t[:, 1] - s[:, 1] * t[:, 0]))
    dot = float(np.sum(s[:, 0] * t[:, 0] + s[:, 1] * t[:, 1]))
    theta = math.atan2(cross, dot) if (cross or dot) else 0.0
    c, si = math.cos(theta), math.sin(theta)
    tx = mean_t[0] - (c * mean_s[0] - si * mean_s[1])
    ty = mean_t[1] - (si * mean_s[0] + c * mean_s[1])
    return Pose2D(tx, ty, theta)


def _matched(
    estimate: np.ndarray, reference: np.ndarray, align: bool, max_dt: float
) -> tuple[np.ndarray, np.ndarray, Pose2D | None]:
    estimate = _check("estimate", estimate)
    reference = _check("reference", reference)
    i_est, i_ref = associate(estimate, reference, max_dt)
    est = estimate[i_est, 1:4]
    ref = reference[i_ref, 1:4]
    transform = None
    if align and est.shape[0] > 0:
        transform = align_se2(est[:, :2], ref[:, :2])
        est = compose(transform.as_array()[None, :], est)
    return est, ref, transform


def ate(
    estimate: np.ndarray, reference: np.ndarray, align: bool = True, max_dt: float = 0.02
) -> TrajectoryStats:
    """Absolute trajectory error of ``estimate`` against ``reference`` (both (n, 4)).

    Translation error: distance between associated positions (m); rotation error: absolute
    heading difference (deg). With ``align`` the estimate is first moved by :func:`align_se2`.
    """
    est, ref, transform = _matched(estimate, reference, align, max_dt)
    error = between(ref, est)
    trans = np.hypot(est[:, 0] - ref[:, 0], est[:, 1] - ref[:, 1])
    return TrajectoryStats(
        metric="ATE",
        translation=ErrorStats.of(trans),
        rotation_deg=ErrorStats.of(np.degrees(np.abs(error[:, 2]))),
        n_matched=int(est.shape[0]),
        n_estimate=int(np.asarray(estimate).shape[0]),
        n_reference=int(np.asarray(reference).shape[0]),
        alignment=transform,
        trans_errors=trans,
    )


def rpe(
    estimate: np.ndarray, reference: np.ndarray, delta: int = 1, max_dt: float = 0.02
) -> TrajectoryStats:
    """Relative pose error over pairs of associated poses ``delta`` apart (evo's ``--delta``).

    Error of a pair ``(i, j)``: ``(Q_i^-1 Q_j)^-1 (P_i^-1 P_j)`` with ``Q`` the reference and
    ``P`` the estimate; its translation norm (m) and absolute angle (deg). RPE does not depend
    on a global alignment.
    """
    if delta < 1:
        raise ValueError(f"delta must be at least 1 pose, got {delta}")
    est, ref, _ = _matched(estimate, reference, False, max_dt)
    if est.shape[0] > delta:
        relative_est = between(est[:-delta], est[delta:])
        relative_ref = between(ref[:-delta], ref[delta:])
        error = between(relative_ref, relative_est)
    else:
        error = np.zeros((0, 3))
    trans = np.hypot(error[:, 0], error[:, 1])
    return TrajectoryStats(
        metric="RPE",
        translation=ErrorStats.of(trans),
        rotation_deg=ErrorStats.of(np.degrees(np.abs(error[:, 2]))),
        n_matched=int(error.shape[0]),
        n_estimate=int(np.asarray(estimate).shape[0]),
        n_reference=int(np.asarray(reference).shape[0]),
        delta=delta,
        trans_errors=trans,
    )
