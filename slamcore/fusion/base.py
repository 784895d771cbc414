"""The motion front-end protocol: what feeds the particle filter its motion input.

A front-end takes odometry, IMU (and optionally scans, for ICP odometry) and answers
``pose_at(t)``: the base pose at time ``t`` (the scan's stamp, laser clock) in the front-end's
own odometry frame. ``diagnostics()`` reports its state (slip flag, time-alignment counts,
ICP quality, extrinsics) as JSON-ready values, ``sensor_weights()`` its sources' reliability.
The filter uses the difference of two such poses as its odometry motion ``u`` (Probabilistic
Robotics 5.4).
"""

from __future__ import annotations

import bisect
from typing import Protocol, runtime_checkable

import numpy as np

from slamcore.geometry import interpolate
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, Pose2D


@runtime_checkable
class MotionFrontEnd(Protocol):
    """Protocol every motion front-end implements."""

    def add_odometry(self, odom: Odometry) -> None: ...

    def add_imu(self, imu: ImuSample) -> None: ...

    def observe_scan(self, scan: LaserScan, laser: LaserSpec | None) -> None:
        """Called by the engine with every scan before ``pose_at(scan.timestamp)``."""
        ...

    def pose_at(self, timestamp: float) -> Pose2D | None:
        """Base pose at ``timestamp`` in the odometry frame, or None when not known yet."""
        ...

    def sensor_weights(self) -> dict[str, float]:
        """Current reliability of each source in [0, 1]."""
        ...

    def diagnostics(self) -> dict[str, object]:
        """JSON-ready state: slip flag, rejected-message counts, weights, extrinsics."""
        ...

    def state_dict(self) -> dict[str, object]:
        """Checkpoint state: numpy arrays and JSON-ready values (:mod:`slamcore.state`)."""
        ...

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Continue from :meth:`state_dict` (of a front-end with the same configuration)."""
        ...


class RawOdometry:
    """Wheel odometry only: poses interpolated in SE(2) between the two bracketing readings.

    The minimal front-end without time alignment or slip checks (no numba, no config); the
    ``raw`` mode of :func:`slamcore.fusion.make_frontend` builds the full
    :class:`slamcore.fusion.raw.OdometryFrontEnd` instead.

    A time after the newest reading is extrapolated at constant velocity for at most
    ``max_extrapolation_s``; beyond that ``pose_at`` returns the newest pose.
    """

    def __init__(self, max_extrapolation_s: float = 0.2, history: int = 2000) -> None:
        self.max_extrapolation_s = max_extrapolation_s
        self._history = history
        self._times: list[float] = []
        self._poses: list[np.ndarray] = []

    def add_odometry(self, odom: Odometry) -> None:
        if self._times and odom.timestamp < self._times[-1]:
            index = bisect.bisect_right(self._times, odom.timestamp)
            self._times.insert(index, odom.timestamp)
            self._poses.insert(index, np.array([odom.x, odom.y, odom.theta]))
        else:
            self._times.append(odom.timestamp)
            self._poses.append(np.array([odom.x, odom.y, odom.theta]))
        if len(self._times) > self._history:
            del self._times[: -self._history]
            del self._poses[: -self._history]

    def add_imu(self, imu: ImuSample) -> None:
        return None

    def observe_scan(self, scan: LaserScan, laser: LaserSpec | None) -> None:
        return None

    def pose_at(self, timestamp: float) -> Pose2D | None:
        times = self._times
        if not times:
            return None
        if len(times) == 1 or timestamp <= times[0]:
            return Pose2D.from_array(self._poses[0] if timestamp <= times[0] else self._poses[-1])
        index = bisect.bisect_left(times, timestamp)
        if index >= len(times):
            t0, t1 = times[-2], times[-1]
            ahead = min(timestamp - t1, self.max_extrapolation_s)
            span = t1 - t0
            fraction = 1.0 + ahead / span if span > 0 else 1.0
            return Pose2D.from_array(interpolate(self._poses[-2], self._poses[-1], fraction))
        t0, t1 = times[index - 1], times[index]
        fraction = (timestamp - t0) / (t1 - t0) if t1 > t0 else 1.0
        return Pose2D.from_array(interpolate(self._poses[index - 1], self._poses[index], fraction))

    @classmethod
    def from_config(cls, config: object, laser: LaserSpec | None = None) -> RawOdometry:
        return cls(max_extrapolation_s=config.time.max_extrapolation_s)

    def sensor_weights(self) -> dict[str, float]:
        return {"odometry": 1.0}

    def state_dict(self) -> dict[str, object]:
        """The buffered readings: times (n,) s and poses (n, 3)."""
        return {
            "times": np.asarray(self._times, dtype=np.float64),
            "poses": np.asarray(self._poses, dtype=np.float64).reshape(-1, 3),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self._times = [float(t) for t in state["times"]]
        self._poses = [row.copy() for row in np.asarray(state["poses"], dtype=np.float64)]

    def diagnostics(self) -> dict[str, object]:
        return {"mode": "raw", "slip": False}
