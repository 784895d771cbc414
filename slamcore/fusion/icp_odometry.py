"""Scan-to-keyframe ICP odometry (modes ``icp`` and ``icp_imu``): mapping without wheels.

Each scan is registered against the current keyframe, seeded by a constant-velocity prediction
(``icp``) or by the gyro-integrated rotation with constant-velocity translation (``icp_imu``).
Along a degenerate direction (a featureless corridor) the prediction replaces ICP's
unconstrained translation; when ICP fails the prediction is used and counted. A new keyframe
is taken after enough motion or when the overlap drops.

Notes
-----
Multi-sensor fusion system paper (file 001), section 2.5: ICP registration replaces the
odometry-only pose estimate to reduce accumulated error.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from slamcore.fusion.config import FusionConfig
from slamcore.fusion.extrinsics import resolve_laser_mount
from slamcore.fusion.icp import PreparedScan, prepare_scan, register
from slamcore.fusion.timing import RateHistory, TimeAligner
from slamcore.fusion.weights import AdaptiveWeights
from slamcore.geometry import between, compose, interpolate
from slamcore.state import prefixed, section
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, Pose2D, wrap_angle

__all__ = ["IcpOdometry"]

KEYFRAME_TRANSLATION = 0.3  # m of motion since the keyframe before a new one
KEYFRAME_ROTATION = math.radians(10.0)
KEYFRAME_MIN_INLIERS = 0.6  # inlier share below which the current scan becomes the keyframe
MAX_HISTORY = 20000  # scan poses kept for interpolation


class IcpOdometry:
    """ICP odometry front-end; wheel odometry is ignored (counted) in these modes."""

    def __init__(self, config: FusionConfig | None = None, laser: LaserSpec | None = None) -> None:
        self.config = config = config or FusionConfig(mode="icp")
        self.mode = config.mode if config.mode in ("icp", "icp_imu") else "icp"
        self.use_imu = self.mode == "icp_imu"
        self.aligner = TimeAligner.from_config(config.time)
        self.weights = AdaptiveWeights(
            config.weights, ("imu", "lidar") if self.use_imu else ("lidar",)
        )
        self.gyro = RateHistory(config.time.buffer_s)
        self.mount = resolve_laser_mount(config.extrinsics, laser)
        self._mount_fixed = laser is not None or config.extrinsics.laser_mount is not None
        self._keyframe: PreparedScan | None = None
        self._keyframe_pose = np.zeros(3)
        self._times: list[float] = []
        self._poses: list[np.ndarray] = []
        self._velocity = np.zeros(3)  # last increment per second, in the base frame
        self.counts = {
            "scans": 0,
            "icp_failures": 0,
            "degenerate_scans": 0,
            "keyframes": 0,
            "odometry_ignored": 0,
            "extrapolated": 0,
            "extrapolation_clamped": 0,
        }
        self.last = {
            "rmse": None,
            "inliers": 0,
            "iterations": 0,
            "degenerate": False,
            "inlier_ratio": 1.0,
        }

    @classmethod
    def from_config(cls, config: FusionConfig, laser: LaserSpec | None = None) -> IcpOdometry:
        return cls(config, laser)

    def add_odometry(self, odom: Odometry) -> None:
        self.counts["odometry_ignored"] += 1

    def add_imu(self, imu: ImuSample) -> None:
        t = self.aligner.accept("imu", imu.timestamp)
        if t is None:
            return
        self.weights.observe_gyro(t, imu.gyro_z)
        self.gyro.add(t, imu.gyro_z)

    def observe_scan(self, scan: LaserScan, laser: LaserSpec | None) -> None:
        t = self.aligner.to_common("laser", scan.timestamp)
        if self._times and t <= self._times[-1]:
            self.aligner.reject("laser", "out_of_order")
            return
        if laser is not None and not self._mount_fixed:
            self.mount, self._mount_fixed = laser.mount, True
        self.counts["scans"] += 1
        prepared = prepare_scan(scan, self.mount, self.config.icp)
        self.weights.observe_lidar(t, prepared.valid_ratio)
        if self._keyframe is None:
            self._start_keyframe(prepared, np.zeros(3))
            self._record(t, np.zeros(3))
            return
        # 1. predict the motion since the last scan, 2. register against the keyframe,
        # 3. keep the prediction where ICP is unconstrained or failed, 4. maybe new keyframe.
        dt = t - self._times[-1]
        predicted = self._predict(self._times[-1], t, dt)
        guess = compose(self._poses[-1], predicted)
        pose = self._register(prepared, guess, t)
        increment = between(self._poses[-1], pose)
        self._velocity = increment / dt if dt > 0 else np.zeros(3)
        self._record(t, pose)
        moved = between(self._keyframe_pose, pose)
        if (
            math.hypot(moved[0], moved[1]) > KEYFRAME_TRANSLATION
            or abs(moved[2]) > KEYFRAME_ROTATION
            or self.last["inlier_ratio"] < KEYFRAME_MIN_INLIERS
        ):
            self._start_keyframe(prepared, pose)

    def _predict(self, t0: float, t1: float, dt: float) -> np.ndarray:
        predicted = self._velocity * dt
        if self.use_imu:
            turned = self.gyro.integrate(t0, t1, self.config.time.max_gap_s)
            if turned is not None and self.weights.weight("imu") >= 0.5:
                predicted[2] = turned
        return predicted

    def _register(self, prepared: PreparedScan, guess: np.ndarray, t: float) -> np.ndarray:
        key = self._keyframe
        relative_guess = between(self._keyframe_pose, guess)
        min_ratio = self.config.icp.min_valid_ratio
        if prepared.valid_ratio < min_ratio:
            self.counts["icp_failures"] += 1
            self.last = {
                "rmse": None,
                "inliers": 0,
                "iterations": 0,
                "degenerate": False,
                "inlier_ratio": 0.0,
            }
            return guess
        result = register(prepared, key, relative_guess, self.config.icp)
        self.last = {
            "rmse": round(result.rmse, 5) if math.isfinite(result.rmse) else None,
            "inliers": result.inliers,
            "iterations": result.iterations,
            "degenerate": result.degenerate_direction is not None,
            "inlier_ratio": result.inlier_ratio,
        }
        if not result.ok or result.rmse > self.config.slip.max_icp_rmse:
            self.counts["icp_failures"] += 1
            self.weights.observe("lidar", t, 2.0)
            return guess
        self.weights.observe("lidar", t, result.rmse / self.config.slip.max_icp_rmse)
        relative = result.pose.copy()
        if result.degenerate_direction is not None:
            self.counts["degenerate_scans"] += 1
            d = result.degenerate_direction
            along = float((relative[:2] - relative_guess[:2]) @ d)
            relative[:2] -= along * d
        pose = compose(self._keyframe_pose, relative)
        if self.use_imu and len(self._times):
            turned = self.gyro.integrate(self._times[-1], t, self.config.time.max_gap_s)
            if turned is not None and t > self._times[-1]:
                icp_turn = wrap_angle(pose[2] - self._poses[-1][2])
                tolerance = self.config.weights.imu_rate_tolerance * (t - self._times[-1])
                self.weights.observe("imu", t, abs(wrap_angle(turned - icp_turn)) / tolerance)
        return pose

    def _start_keyframe(self, prepared: PreparedScan, pose: np.ndarray) -> None:
        self._keyframe = prepared
        self._keyframe_pose = np.asarray(pose, dtype=np.float64).copy()
        self.counts["keyframes"] += 1

    def _record(self, t: float, pose: np.ndarray) -> None:
        self._times.append(t)
        self._poses.append(np.asarray(pose, dtype=np.float64))
        if len(self._times) > MAX_HISTORY:
            del self._times[: -MAX_HISTORY // 2]
            del self._poses[: -MAX_HISTORY // 2]

    def pose_at(self, timestamp: float) -> Pose2D | None:
        if not self._times:
            return None
        t = self.aligner.to_common("laser", timestamp)
        times = self._times
        if t <= times[0]:
            return Pose2D.from_array(self._poses[0])
        if t >= times[-1]:
            ahead = t - times[-1]
            if ahead > 0:
                self.counts["extrapolated"] += 1
                if ahead > self.config.time.max_extrapolation_s:
                    self.counts["extrapolation_clamped"] += 1
            ahead = min(ahead, self.config.time.max_extrapolation_s)
            return Pose2D.from_array(compose(self._poses[-1], self._velocity * ahead))
        k = bisect.bisect_right(times, t)
        t0, t1 = times[k - 1], times[k]
        fraction = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return Pose2D.from_array(interpolate(self._poses[k - 1], self._poses[k], fraction))

    def sensor_weights(self) -> dict[str, float]:
        return self.weights.weights()

    def state_dict(self) -> dict[str, object]:
        """Everything that changes as messages arrive: numpy arrays and JSON-ready values."""
        mount = self.mount
        state: dict[str, object] = {
            "mount": [mount.x, mount.y, mount.theta],
            "mount_fixed": self._mount_fixed,
            "keyframe_pose": self._keyframe_pose,
            "times": np.asarray(self._times, dtype=np.float64),
            "poses": np.array(self._poses, dtype=np.float64).reshape(-1, 3),
            "velocity": self._velocity,
            "counts": dict(self.counts),
            "last": dict(self.last),
            "has_keyframe": self._keyframe is not None,
        }
        state.update(prefixed("aligner", self.aligner.state_dict()))
        state.update(prefixed("weights", self.weights.state_dict()))
        state.update(prefixed("gyro", self.gyro.state_dict()))
        if self._keyframe is not None:
            state.update(prefixed("keyframe", self._keyframe.state_dict()))
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Continue from :meth:`state_dict` (of a front-end with the same configuration)."""
        self.mount = Pose2D(*(float(v) for v in state["mount"]))
        self._mount_fixed = bool(state["mount_fixed"])
        self._keyframe_pose = np.array(state["keyframe_pose"], dtype=np.float64)
        self._times = [float(t) for t in state["times"]]
        self._poses = [row.copy() for row in np.asarray(state["poses"], dtype=np.float64)]
        self._velocity = np.array(state["velocity"], dtype=np.float64)
        self.counts = {str(k): int(v) for k, v in state["counts"].items()}
        self.last = dict(state["last"])
        self.aligner.load_state_dict(section(state, "aligner"))
        self.weights.load_state_dict(section(state, "weights"))
        self.gyro.load_state_dict(section(state, "gyro"))
        self._keyframe = (
            PreparedScan.from_state_dict(section(state, "keyframe"))
            if state["has_keyframe"]
            else None
        )

    def diagnostics(self) -> dict[str, object]:
        mount = self.mount
        return {
            "mode": self.mode,
            "slip": False,
            **self.counts,
            "icp": {k: v for k, v in self.last.items()},
            "time": self.aligner.diagnostics(),
            "laser_mount": [round(mount.x, 5), round(mount.y, 5), round(mount.theta, 6)],
            "weights": self.weights.weights(),
        }
