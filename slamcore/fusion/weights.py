"""Adaptive sensor weights from innovations.

Each source keeps an exponentially smoothed, normalised innovation ``e`` (1.0 = the source
disagrees with its reference by exactly its tolerance). Its weight is
``1 / (1 + (e / innovation_scale)**2)``, clipped to ``[min_weight, 1]``: a misbehaving source
(slipping wheels, a saturated gyro, a blinded LiDAR) loses weight, and regains it as its
innovations shrink again.

Notes
-----
Multi-sensor fusion system paper (file 001), section 2.4: the confidence of each sensor is
adjusted from its measurement quality, a failing sensor is down-weighted and the others
compensate.
"""

from __future__ import annotations

import math

from slamcore.fusion.config import AdaptiveWeightsConfig

__all__ = ["AdaptiveWeights", "SOURCES"]

SOURCES = ("odometry", "imu", "lidar")
SATURATED_INNOVATION = 10.0  # normalised innovation recorded for a saturated gyro sample


class AdaptiveWeights:
    """Reliability in [0, 1] of odometry, IMU and LiDAR, updated from innovations."""

    def __init__(self, config: AdaptiveWeightsConfig, sources: tuple[str, ...] = SOURCES) -> None:
        self.config = config
        self.innovation = dict.fromkeys(sources, 0.0)
        self.last_time: dict[str, float] = {}
        self.observations = dict.fromkeys(sources, 0)

    def observe(self, source: str, timestamp: float, normalised_innovation: float) -> None:
        """Fold one innovation (in units of the source's tolerance) into the running average."""
        if source not in self.innovation:
            self.innovation[source] = 0.0
            self.observations[source] = 0
        value = (
            normalised_innovation
            if math.isfinite(normalised_innovation)
            else (SATURATED_INNOVATION)
        )
        last = self.last_time.get(source)
        dt = 0.0 if last is None else max(timestamp - last, 0.0)
        alpha = 1.0 if last is None else 1.0 - math.exp(-dt / self.config.time_constant_s)
        # A minimum gain keeps bursts of same-time messages from freezing the average.
        alpha = max(alpha, 0.02)
        self.innovation[source] += alpha * (value - self.innovation[source])
        self.last_time[source] = timestamp if last is None else max(last, timestamp)
        self.observations[source] += 1

    def observe_lidar(self, timestamp: float, valid_ratio: float) -> None:
        """LiDAR innovation from its valid-return share (0 at or above the configured minimum)."""
        floor = self.config.lidar_min_valid_ratio
        shortfall = 0.0 if floor <= 0.0 else max(0.0, floor - valid_ratio) / floor
        self.observe("lidar", timestamp, 3.0 * self.config.innovation_scale * shortfall)

    def observe_gyro(self, timestamp: float, gyro_z: float) -> bool:
        """Record saturation of a gyro sample; returns True when saturated."""
        if abs(gyro_z) >= self.config.gyro_saturation:
            self.observe("imu", timestamp, SATURATED_INNOVATION)
            return True
        return False

    def state_dict(self) -> dict[str, object]:
        return {
            "innovation": dict(self.innovation),
            "last_time": dict(self.last_time),
            "observations": dict(self.observations),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.innovation = {str(k): float(v) for k, v in state["innovation"].items()}
        self.last_time = {str(k): float(v) for k, v in state["last_time"].items()}
        self.observations = {str(k): int(v) for k, v in state["observations"].items()}

    def weight(self, source: str) -> float:
        if not self.config.enabled:
            return 1.0
        e = self.innovation.get(source, 0.0) / self.config.innovation_scale
        return max(self.config.min_weight, min(1.0, 1.0 / (1.0 + e * e)))

    def weights(self) -> dict[str, float]:
        return {source: round(float(self.weight(source)), 4) for source in self.innovation}
