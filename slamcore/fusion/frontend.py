"""Shared machinery of the odometry-based front-ends (raw, EKF, heading threshold).

A front-end time-aligns and buffers odometry and IMU messages, replays them through its fusion
kernel when a pose is asked for, interpolates the fused trajectory to scan time and, at every
scan, cross-checks the wheel motion against ICP to flag wheel slip, adapt the sensor weights,
correct the motion while the wheels slip and feed the online laser-mount estimator.
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np

from slamcore.fusion.config import FusionConfig
from slamcore.fusion.extrinsics import MountEstimator, laser_increment, resolve_laser_mount
from slamcore.fusion.icp import IcpResult, PreparedScan, prepare_scan, register
from slamcore.fusion.timing import KIND_IMU, KIND_ODOM, MessageBuffer, RateHistory, TimeAligner
from slamcore.fusion.weights import AdaptiveWeights
from slamcore.geometry import between, compose, interpolate, inverse
from slamcore.state import prefixed, section
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, Pose2D, wrap_angle

__all__ = ["FusionFrontEnd", "SlipCheck", "compare_motion"]

MOUNT_UPDATE_EVERY = 10  # informative increment pairs between two mount re-estimates
BIAS_MAX_RATE = 0.05  # rad/s: scan pairs turning faster do not update the gyro bias
BIAS_HISTORY = 4096  # bias updates kept (about 4.5 min at 15 Hz; the buffer holds 30 s)


def compare_motion(
    odometry: np.ndarray, icp: IcpResult, config: FusionConfig
) -> tuple[float, np.ndarray]:
    """Normalised disagreement of an odometry increment with an ICP increment (both (3,)).

    Returns ``(innovation, corrected)``: the innovation is 1.0 at the slip threshold; the
    corrected increment takes ICP's translation except along a degenerate direction, where ICP
    is unconstrained and the odometry is kept.
    """
    slip = config.slip
    delta = icp.pose[:2] - odometry[:2]
    corrected = icp.pose.copy()
    if icp.degenerate_direction is not None:
        along = float(delta @ icp.degenerate_direction)
        delta = delta - along * icp.degenerate_direction
        corrected[:2] = corrected[:2] - along * icp.degenerate_direction
    threshold = max(slip.translation_threshold, slip.relative_threshold * math.hypot(*odometry[:2]))
    e_translation = math.hypot(*delta) / threshold
    e_rotation = abs(wrap_angle(icp.pose[2] - odometry[2])) / slip.rotation_threshold
    return max(e_translation, e_rotation), corrected


class SlipCheck:
    """Outcome of the last scan's ICP cross-check (for diagnostics)."""

    __slots__ = ("innovation", "rmse", "inliers", "degenerate", "ok")

    def __init__(self) -> None:
        self.innovation = 0.0
        self.rmse = math.inf
        self.inliers = 0
        self.degenerate = False
        self.ok = False

    def state_dict(self) -> dict[str, object]:
        return {name: getattr(self, name) for name in self.__slots__}

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.innovation, self.rmse = float(state["innovation"]), float(state["rmse"])
        self.inliers, self.degenerate = int(state["inliers"]), bool(state["degenerate"])
        self.ok = bool(state["ok"])

    def as_dict(self) -> dict[str, object]:
        return {
            "ok": self.ok,
            "innovation": round(self.innovation, 4),
            "rmse": round(self.rmse, 5) if math.isfinite(self.rmse) else None,
            "inliers": self.inliers,
            "degenerate": self.degenerate,
        }


class FusionFrontEnd:
    """Base class: subclasses set ``mode``, the state layout and implement ``_replay``.

    ``pose_rows_all`` says whether every buffered message carries a pose sample (EKF) or only
    odometry messages do (raw, heading threshold). ``uses_imu`` says whether IMU messages enter
    the buffer.
    """

    mode = "base"
    state_size = 3
    cov_size = 1
    pose_rows_all = False
    uses_imu = False
    corrects_slip = True  # replace the fused increment by ICP's while it disagrees
    bias_param_index: int | None = None  # kernel parameter switching standstill bias learning

    def __init__(self, config: FusionConfig | None = None, laser: LaserSpec | None = None) -> None:
        self.config = config = config or FusionConfig()
        self.aligner = TimeAligner.from_config(config.time)
        self.buffer = MessageBuffer(self.state_size, self.cov_size, keep_s=config.time.buffer_s)
        self.weights = AdaptiveWeights(config.weights)
        self.gyro = RateHistory(config.time.buffer_s)
        self.mount = resolve_laser_mount(config.extrinsics, laser)
        self._mount_fixed = laser is not None or config.extrinsics.laser_mount is not None
        self.mount_estimator = (
            MountEstimator(config.extrinsics) if config.extrinsics.online_estimation else None
        )
        self._pairs_since_update = 0
        self.gyro_bias = 0.0  # rad/s, from gyro vs ICP rotation; removed before fusion
        # ICP rotations waiting until every gyro sample of their interval can have arrived.
        self._gyro_checks: deque[tuple[float, float, float, bool]] = deque()
        # The bias in effect from each time on: applied by message time, not arrival time.
        self._bias_times: list[float] = [-math.inf]
        self._bias_values: list[float] = [0.0]
        self._previous_scan: PreparedScan | None = None
        self._last_icp: tuple[np.ndarray, float] | None = None  # increment and its interval
        self._previous_scan_time = -math.inf
        self._correction_times: list[float] = [-math.inf]
        self._corrections: list[np.ndarray] = [np.zeros(3)]
        self.slip = False
        self.check = SlipCheck()
        self.counts = {
            "scans": 0,
            "slip_scans": 0,
            "icp_failures": 0,
            "extrapolated": 0,
            "extrapolation_clamped": 0,
            "before_first_odometry": 0,
            "no_odometry": 0,
        }

    @classmethod
    def from_config(cls, config: FusionConfig, laser: LaserSpec | None = None) -> FusionFrontEnd:
        return cls(config, laser)

    # ------------------------------------------------------------------------------ input
    def add_odometry(self, odom: Odometry) -> None:
        t = self.aligner.accept("odometry", odom.timestamp)
        if t is None:
            return
        values = (
            odom.x,
            odom.y,
            odom.theta,
            math.nan if odom.v is None else odom.v,
            math.nan if odom.omega is None else odom.omega,
            self.weights.weight("odometry"),
        )
        if not self.buffer.insert(t, KIND_ODOM, values):
            self.aligner.reject("odometry", "duplicate")

    def add_imu(self, imu: ImuSample) -> None:
        t = self.aligner.accept("imu", imu.timestamp)
        if t is None:
            return
        self.weights.observe_gyro(t, imu.gyro_z)
        self.gyro.add(t, imu.gyro_z)
        if not self.uses_imu:
            return
        yaw = (
            math.nan
            if imu.yaw is None
            else wrap_angle(imu.yaw - self.config.extrinsics.imu_yaw_offset)
        )
        # Column 3 gets the bias-corrected rate at replay (see _apply_gyro_bias).
        values = (imu.gyro_z, yaw, self.weights.weight("imu"), imu.gyro_z)
        if not self.buffer.insert(t, KIND_IMU, values):
            self.aligner.reject("imu", "duplicate")

    def observe_scan(self, scan: LaserScan, laser: LaserSpec | None) -> None:
        t = self.aligner.to_common("laser", scan.timestamp)
        if t < self._previous_scan_time:
            self.aligner.reject("laser", "out_of_order")
            return
        if laser is not None and not self._mount_fixed:
            self.mount = laser.mount
            self._mount_fixed = True
        self.counts["scans"] += 1
        learns_bias = self.config.ekf.icp_bias_gain > 0.0 and self.config.slip.enabled
        if learns_bias and self.bias_param_index is not None:
            # With scans the bias is learnt from ICP (standing still included); two learners
            # of the same bias would each subtract it.
            self._params[self.bias_param_index] = 0.0
        prepared = prepare_scan(scan, self.mount, self.config.icp)
        self.weights.observe_lidar(t, prepared.valid_ratio)
        self.slip = False
        if self._previous_scan is not None and self.config.slip.enabled:
            self._cross_check(self._previous_scan, prepared, self._previous_scan_time, t)
        self._previous_scan = prepared
        self._previous_scan_time = t

    # ----------------------------------------------------------------------------- output
    def pose_at(self, timestamp: float) -> Pose2D | None:
        t = self.aligner.to_common("laser", timestamp)
        fused = self._fused_pose(t, count=True)
        if fused is None:
            return None
        index = bisect.bisect_right(self._correction_times, t) - 1
        return Pose2D.from_array(compose(self._corrections[index], fused))

    def covers(self, timestamp: float) -> bool:
        """Whether motion data reaches ``timestamp`` (laser clock) without extrapolation."""
        rows = self._pose_rows()
        t = self.aligner.to_common("laser", timestamp)
        return rows.size > 0 and self.buffer.times[rows[-1]] >= t

    def sensor_weights(self) -> dict[str, float]:
        return self.weights.weights()

    def diagnostics(self) -> dict[str, object]:
        mount = self.mount
        out: dict[str, object] = {
            "mode": self.mode,
            "slip": self.slip,
            **self.counts,
            "icp": self.check.as_dict(),
            "time": self.aligner.diagnostics(),
            "laser_mount": [round(mount.x, 5), round(mount.y, 5), round(mount.theta, 6)],
            "weights": self.weights.weights(),
        }
        if self.uses_imu:
            out["gyro_bias_icp"] = round(self.gyro_bias, 7)
        if self.mount_estimator is not None:
            out["mount_pairs"] = len(self.mount_estimator.pairs)
        return out

    # -------------------------------------------------------------------------- checkpoints
    def state_dict(self) -> dict[str, object]:
        """Everything that changes as messages arrive: numpy arrays and JSON-ready values."""
        mount = self.mount
        state: dict[str, object] = {
            "mount": [mount.x, mount.y, mount.theta],
            "mount_fixed": self._mount_fixed,
            "pairs_since_update": self._pairs_since_update,
            "gyro_bias": self.gyro_bias,
            "gyro_checks": [list(check) for check in self._gyro_checks],
            "bias_times": list(self._bias_times),
            "bias_values": list(self._bias_values),
            "previous_scan_time": self._previous_scan_time,
            "correction_times": list(self._correction_times),
            "corrections": np.array(self._corrections, dtype=np.float64).reshape(-1, 3),
            "slip": self.slip,
            "counts": dict(self.counts),
            "params": getattr(self, "_params", None),
            "last_icp": None if self._last_icp is None else self._last_icp[1],
            "has_previous_scan": self._previous_scan is not None,
        }
        if self._last_icp is not None:
            state["last_icp_pose"] = self._last_icp[0]
        for name, part in self._parts():
            state.update(prefixed(name, part.state_dict()))
        if self.mount_estimator is not None:
            state.update(prefixed("mount_estimator", self.mount_estimator.state_dict()))
        if self._previous_scan is not None:
            state.update(prefixed("previous_scan", self._previous_scan.state_dict()))
        return state

    def _parts(self) -> tuple[tuple[str, object], ...]:
        """The parts with a state of their own, by checkpoint prefix."""
        return (
            ("aligner", self.aligner),
            ("buffer", self.buffer),
            ("weights", self.weights),
            ("gyro", self.gyro),
            ("check", self.check),
        )

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Continue from :meth:`state_dict` (of a front-end with the same configuration)."""
        self.mount = Pose2D(*(float(v) for v in state["mount"]))
        self._mount_fixed = bool(state["mount_fixed"])
        self._pairs_since_update = int(state["pairs_since_update"])
        self.gyro_bias = float(state["gyro_bias"])
        self._gyro_checks = deque(
            (float(t0), float(t1), float(rotation), bool(learn))
            for t0, t1, rotation, learn in state["gyro_checks"]
        )
        self._bias_times = [float(t) for t in state["bias_times"]]
        self._bias_values = [float(v) for v in state["bias_values"]]
        self._previous_scan_time = float(state["previous_scan_time"])
        self._correction_times = [float(t) for t in state["correction_times"]]
        self._corrections = [row.copy() for row in np.asarray(state["corrections"])]
        self.slip = bool(state["slip"])
        self.counts = {str(k): int(v) for k, v in state["counts"].items()}
        if state.get("params") is not None:
            self._params = np.array(state["params"], dtype=np.float64)
        last_icp = state.get("last_icp")
        self._last_icp = (
            None
            if last_icp is None
            else (np.array(state["last_icp_pose"], dtype=np.float64), float(last_icp))
        )
        for name, part in self._parts():
            part.load_state_dict(section(state, name))
        if self.mount_estimator is not None:
            self.mount_estimator.load_state_dict(section(state, "mount_estimator"))
        self._previous_scan = (
            PreparedScan.from_state_dict(section(state, "previous_scan"))
            if state["has_previous_scan"]
            else None
        )

    # --------------------------------------------------------------------------- internals
    def _replay(self, start: int, stop: int) -> None:
        """Recompute state rows ``start..stop`` of the buffer (subclasses)."""
        raise NotImplementedError

    def _process(self) -> None:
        buffer = self.buffer
        if buffer.valid_upto < buffer.count:
            self._apply_gyro_bias(buffer.valid_upto, buffer.count)
            self._replay(buffer.valid_upto, buffer.count)
            buffer.valid_upto = buffer.count

    def _apply_gyro_bias(self, start: int, stop: int) -> None:
        """Write ``gyro - bias(t)`` into column 3 of the IMU rows ``start..stop``."""
        b = self.buffer
        rows = start + np.flatnonzero(b.kinds[start:stop] == KIND_IMU)
        if rows.size == 0:
            return
        index = np.searchsorted(self._bias_times, b.times[rows], side="right") - 1
        b.values[rows, 3] = b.values[rows, 0] - np.asarray(self._bias_values)[index]

    def _pose_rows(self) -> np.ndarray:
        n = self.buffer.count
        if self.pose_rows_all:
            return np.arange(n)
        return np.flatnonzero(self.buffer.kinds[:n] == KIND_ODOM)

    def _extrapolate(self, rows: np.ndarray, dt: float) -> np.ndarray:
        """Fused pose ``dt`` seconds after the newest pose row, at constant velocity."""
        return self._extrapolate_table(rows, self.buffer.states, dt)

    def _extrapolate_table(self, rows: np.ndarray, table: np.ndarray, dt: float) -> np.ndarray:
        times = self.buffer.times
        last = table[rows[-1], :3]
        if rows.size < 2:
            return last.copy()
        span = times[rows[-1]] - times[rows[-2]]
        if span <= 0.0:
            return last.copy()
        return interpolate(table[rows[-2], :3], last, 1.0 + dt / span)

    def _fused_pose(self, t: float, count: bool = False) -> np.ndarray | None:
        """Fused (uncorrected) base pose at common time ``t``, or None before any odometry."""
        self._process()
        return self._interpolated(self._pose_rows(), self.buffer.states, t, count)

    def _wheel_pose(self, t: float) -> np.ndarray | None:
        """Raw wheel-odometry pose at common time ``t`` (odometry frame)."""
        rows = np.flatnonzero(self.buffer.kinds[: self.buffer.count] == KIND_ODOM)
        return self._interpolated(rows, self.buffer.values, t, False, wheels=True)

    def _interpolated(
        self, rows: np.ndarray, table: np.ndarray, t: float, count: bool, wheels: bool = False
    ) -> np.ndarray | None:
        if rows.size == 0:
            if count:
                self.counts["no_odometry"] += 1
            return None
        times = self.buffer.times[rows]
        if t <= times[0]:
            if count and t < times[0]:
                self.counts["before_first_odometry"] += 1
            return table[rows[0], :3].copy()
        if t >= times[-1]:
            ahead = t - times[-1]
            if ahead > 0.0 and count:
                self.counts["extrapolated"] += 1
                if ahead > self.config.time.max_extrapolation_s:
                    self.counts["extrapolation_clamped"] += 1
            ahead = min(ahead, self.config.time.max_extrapolation_s)
            if wheels:
                return self._extrapolate_table(rows, table, ahead)
            return self._extrapolate(rows, ahead)
        k = int(np.searchsorted(times, t, side="right"))
        t0, t1 = times[k - 1], times[k]
        fraction = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return interpolate(table[rows[k - 1], :3], table[rows[k], :3], fraction)

    def _cross_check(
        self, previous: PreparedScan, current: PreparedScan, t_prev: float, t_now: float
    ) -> None:
        """ICP of this scan against the previous one, compared with the fused motion."""
        pose_prev = self._fused_pose(t_prev)
        pose_now = self._fused_pose(t_now)
        check = self.check = SlipCheck()
        if pose_prev is None or pose_now is None:
            return
        if min(previous.valid_ratio, current.valid_ratio) < self.config.icp.min_valid_ratio:
            self.weights.observe("lidar", t_now, 3.0)
            return
        odometry = between(pose_prev, pose_now)
        # Seed ICP from its own last increment (constant velocity), not from the odometry: the
        # result then depends on the scans only, not on which odometry had arrived in time.
        dt = t_now - t_prev
        prior = odometry
        if self._last_icp is not None and self._last_icp[1] > 0.0:
            prior = self._last_icp[0] * (dt / self._last_icp[1])
        result = register(current, previous, prior, self.config.icp)
        check.rmse, check.inliers = result.rmse, result.inliers
        check.degenerate = result.degenerate_direction is not None
        if not result.ok or result.rmse > self.config.slip.max_icp_rmse:
            self.counts["icp_failures"] += 1
            self._last_icp = None
            self.weights.observe("lidar", t_now, 2.0)
            return
        check.ok = True
        self._last_icp = (result.pose.copy(), dt)
        self.weights.observe("lidar", t_now, result.rmse / self.config.slip.max_icp_rmse)
        # Slip is a property of the wheels: judge the raw wheel increment, but correct the
        # fused one (the IMU may already have fixed the heading part of a slip).
        wheels = between(self._wheel_pose(t_prev), self._wheel_pose(t_now))
        wheel_innovation, _ = compare_motion(wheels, result, self.config)
        fused_innovation, corrected = compare_motion(odometry, result, self.config)
        check.innovation = wheel_innovation
        self.weights.observe("odometry", t_now, wheel_innovation)
        self._gyro_checks.append((t_prev, t_now, float(result.pose[2]), not check.degenerate))
        self._drain_gyro_checks()
        self.slip = wheel_innovation > 1.0
        if self.slip:
            self.counts["slip_scans"] += 1
        # While the wheels slip their translation is not trusted either, even when the fused
        # increment (heading fixed by the IMU) stays inside the thresholds.
        disagrees = self.slip or fused_innovation > 1.0
        if disagrees and self.corrects_slip and self.config.slip.correct_with_icp:
            self._add_correction(t_prev, t_now, pose_prev, pose_now, corrected)
        elif not self.slip and self.mount_estimator is not None and not check.degenerate:
            self._update_mount(wheels, result.pose)

    def _drain_gyro_checks(self) -> None:
        """Compare the gyro with ICP over intervals that late IMU data can no longer change.

        Deferring by the out-of-order window keeps the bias estimate (and so the fused result)
        independent of the order in which messages arrived.
        """
        newest = self.aligner.newest.get("imu")
        if newest is None:
            return
        horizon = newest - self.config.time.out_of_order_window_s
        while self._gyro_checks and self._gyro_checks[0][1] <= horizon:
            t0, t1, rotation, learn = self._gyro_checks.popleft()
            self._observe_gyro_against(rotation, t0, t1, learn_bias=learn)

    def _observe_gyro_against(
        self, rotation: float, t0: float, t1: float, learn_bias: bool = True
    ) -> None:
        turned = self.gyro.integrate(t0, t1, self.config.time.max_gap_s)
        if turned is None or t1 <= t0:
            return
        tolerance = self.config.weights.imu_rate_tolerance * (t1 - t0)
        disagreement = wrap_angle(turned - rotation)
        self.weights.observe("imu", t1, abs(disagreement - self.gyro_bias * (t1 - t0)) / tolerance)
        gain = self.config.ekf.icp_bias_gain
        slow = abs(rotation) < BIAS_MAX_RATE * (t1 - t0)
        if gain > 0.0 and learn_bias and slow and abs(disagreement) < tolerance:
            # Scan matching measures slow turns without drift (a sweeping LiDAR skews fast
            # ones): track the gyro bias from it.
            self.gyro_bias += gain * (disagreement / (t1 - t0) - self.gyro_bias)
            self._bias_times.append(t1)
            self._bias_values.append(self.gyro_bias)
            if len(self._bias_times) > BIAS_HISTORY:
                del self._bias_times[1 : BIAS_HISTORY // 2]
                del self._bias_values[1 : BIAS_HISTORY // 2]
            later = int(np.searchsorted(self.buffer.times[: self.buffer.count], t1, side="right"))
            self.buffer.valid_upto = min(self.buffer.valid_upto, later)

    def _add_correction(
        self,
        t_prev: float,
        t_now: float,
        pose_prev: np.ndarray,
        pose_now: np.ndarray,
        increment: np.ndarray,
    ) -> None:
        """Make the corrected trajectory follow ``increment`` between the two scans."""
        index = bisect.bisect_right(self._correction_times, t_prev) - 1
        corrected_prev = compose(self._corrections[index], pose_prev)
        frame = compose(compose(corrected_prev, increment), inverse(pose_now))
        self._correction_times.append(t_now)
        self._corrections.append(frame)

    def _update_mount(self, base_motion: np.ndarray, icp_base_motion: np.ndarray) -> None:
        estimator = self.mount_estimator
        if estimator.add(base_motion, laser_increment(icp_base_motion, self.mount)):
            self._pairs_since_update += 1
        if self._pairs_since_update >= MOUNT_UPDATE_EVERY:
            self._pairs_since_update = 0
            estimate = estimator.estimate()
            if estimate is not None:
                self.mount = estimate
