"""Pose tracking between filter updates: match each scan against the best particle's map.

The filter processes a scan only after enough motion (GMapping's linear/angular update), but a
robot needs a pose at every scan. Between updates the tracker starts from the best particle's
pose composed with the odometry since that update, and scan-matches a subsampled scan against
the best particle's map. Nothing is written into any map, so the filter's state is untouched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.engine.intake import subsample

__all__ = ["TrackResult", "PoseTracker"]


@dataclass(frozen=True, slots=True)
class TrackResult:
    pose: np.ndarray  # (3,) tracked base pose in the map frame
    score: float  # matcher score (0 when not matched)
    matched: bool  # False: the odometry guess is returned


class PoseTracker:
    """Scan-to-map tracking against one particle's map.

    Parameters
    ----------
    matcher : a scan matcher with ``match(maps, particle, initial_pose, points)``.
    max_points : beams used per scan (evenly subsampled), count.
    min_points : fewer usable points than this return the odometry guess.
    min_score : matches scoring below this return the odometry guess.
    """

    def __init__(
        self, matcher, max_points: int = 90, min_points: int = 10, min_score: float = 0.0
    ) -> None:
        self.matcher = matcher
        self.max_points = max_points
        self.min_points = min_points
        self.min_score = min_score

    def track(self, maps, particle: int, guess: np.ndarray, points: np.ndarray) -> TrackResult:
        """Match ``points`` (m, 2, base frame) starting at ``guess`` (3,) in ``particle``'s map."""
        guess = np.asarray(guess, dtype=np.float64)
        if points.shape[0] < self.min_points:
            return TrackResult(guess, 0.0, False)
        result = self.matcher.match(maps, particle, guess, subsample(points, self.max_points))
        if not result.ok or result.score < self.min_score:
            return TrackResult(guess, float(result.score), False)
        return TrackResult(np.asarray(result.pose, dtype=np.float64), float(result.score), True)
