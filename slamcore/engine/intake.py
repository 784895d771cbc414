"""Sensor intake shared by the mapping engine and the localizer.

Both take odometry, IMU and scans the same way: timestamps are checked per sensor, motion goes
to the odometry front-end (:mod:`slamcore.fusion`), the laser's geometry is taken from the first
scan when none was given, and each scan becomes its usable end points in the base frame. Both
report a :class:`slamcore.types.PoseEstimate` built here, with the particle cloud's covariance.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from slamcore.engine._sampling_kernels import normal_space_index
from slamcore.fusion.base import MotionFrontEnd
from slamcore.geometry import transform_points, wrap_angles
from slamcore.state import prefixed, section
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, PoseEstimate, TimestampGuard

__all__ = [
    "IntakeInput",
    "RangeLimits",
    "ScanIntake",
    "SensorIntake",
    "cloud_covariance",
    "normal_space_subsample",
    "subsample",
]


@dataclass(frozen=True)
class RangeLimits:
    """Which returns of a scan are used (m).

    ``max_range``: beams at or beyond it are "no return" (None = the laser's);
    ``max_usable_range``: longer beams are not used for matching (GMapping's maxUrange);
    ``max_clear_range``: no-return beams clear free space up to this (0 = off);
    ``max_free_range``: free space is written only this far from the laser (None = all).
    """

    max_range: float | None = None
    max_usable_range: float = np.inf
    max_clear_range: float = 0.0
    max_free_range: float | None = None


@dataclass(frozen=True)
class ScanIntake:
    """One scan taken in: the front-end's odometry pose at its time (None = no odometry yet)
    and its usable end points (m, 2) in the base frame."""

    odom_pose: np.ndarray | None
    points: np.ndarray

    @property
    def n_usable(self) -> int:
        return int(self.points.shape[0])


class SensorIntake:
    """Checks and routes sensor input to the front-end; turns scans into end points.

    Parameters
    ----------
    frontend : the odometry front-end (:func:`slamcore.fusion.make_frontend`).
    laser : the LiDAR; None takes the geometry of the first scan (mount at the base origin).
    out_of_order_window_s : odometry and IMU may arrive this much out of order (the front-end's
        alignment window; it rejects, and counts, anything older). Scans must be in order.
    limits : which returns are used.
    online_mount : use the front-end's online estimate of the laser mount when it has one.
    """

    def __init__(
        self,
        frontend: MotionFrontEnd,
        laser: LaserSpec | None = None,
        out_of_order_window_s: float = 0.0,
        limits: RangeLimits | None = None,
        online_mount: bool = False,
    ) -> None:
        self.frontend = frontend
        self.laser = laser
        window = float(out_of_order_window_s)
        self.guard = TimestampGuard(tolerances={"odometry": window, "imu": window})
        self.limits = limits or RangeLimits()
        self.online_mount = bool(online_mount)

    def add_odometry(self, odom: Odometry) -> None:
        """Feed a wheel odometry reading; timestamps must not go backwards."""
        self.guard.check("odometry", odom.timestamp)
        self.frontend.add_odometry(odom)

    def add_imu(self, imu: ImuSample) -> None:
        """Feed an IMU sample; timestamps must not go backwards."""
        self.guard.check("imu", imu.timestamp)
        self.frontend.add_imu(imu)

    def take_scan(self, scan: LaserScan) -> ScanIntake:
        """Check ``scan``, show it to the front-end, and return its odometry pose and points."""
        if self.laser is None:
            self.laser = LaserSpec.from_scan(scan)
        self.laser.check(scan)
        self.guard.check("scan", scan.timestamp)
        self.frontend.observe_scan(scan, self.laser)
        odom_pose = self.frontend.pose_at(scan.timestamp)
        return ScanIntake(
            None if odom_pose is None else odom_pose.as_array(), self.scan_points(scan)
        )

    def scan_points(self, scan: LaserScan) -> np.ndarray:
        """Usable end points (m, 2) in the base frame: a return, not beyond the limits.

        A range of 0 is "no return" too: many LiDARs report it so (GMapping skips them).
        """
        limits = self.limits
        mask = scan.valid_mask()
        with np.errstate(invalid="ignore"):
            mask &= (scan.ranges <= limits.max_usable_range) & (scan.ranges > 0.0)
            if limits.max_range is not None:
                mask &= scan.ranges < limits.max_range
        ranges = scan.ranges[mask].astype(np.float64)
        angles = scan.angles()[mask]
        local = np.column_stack((ranges * np.cos(angles), ranges * np.sin(angles)))
        return np.ascontiguousarray(transform_points(self.mount(), local))

    def mount(self) -> np.ndarray:
        """Laser pose in the base frame (3,): the front-end's online estimate when used."""
        mount = self.laser.mount
        if self.online_mount:
            mount = getattr(self.frontend, "mount", None) or mount
        return mount.as_array() if hasattr(mount, "as_array") else np.asarray(mount, dtype=float)

    def state_dict(self) -> dict[str, object]:
        """The timestamp guard's and the front-end's state (the laser is the engine's)."""
        state: dict[str, object] = {"guard": self.guard.state_dict()}
        state.update(prefixed("frontend", self.frontend.state_dict()))
        return state

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.guard.load_state_dict(state["guard"])
        self.frontend.load_state_dict(section(state, "frontend"))

    def estimate(
        self,
        scan: LaserScan,
        pose: np.ndarray,
        cloud: tuple[np.ndarray, np.ndarray],
        n_effective: float,
        updated: bool,
        score: float,
        started: float,
        diagnostics: dict[str, object],
        reference: np.ndarray | None = None,
    ) -> PoseEstimate:
        """The :class:`PoseEstimate` of ``scan`` at ``pose`` (3,).

        ``cloud`` is the particles' poses (N, 3) and normalized weights (N,); its covariance is
        taken about ``reference`` (default: the heaviest particle). ``started`` is the
        ``time.perf_counter()`` at which the scan arrived; ``diagnostics`` gets the front-end's.
        """
        frontend_diagnostics = getattr(self.frontend, "diagnostics", None)
        if frontend_diagnostics is not None:
            diagnostics["frontend"] = frontend_diagnostics()
        sensor_weights = dict(self.frontend.sensor_weights())
        sensor_weights["lidar"] = float(diagnostics["usable_beams"]) / max(scan.n_beams, 1)
        poses, weights = cloud
        return PoseEstimate(
            timestamp=scan.timestamp,
            x=float(pose[0]),
            y=float(pose[1]),
            theta=float(pose[2]),
            covariance=cloud_covariance(poses, weights, reference),
            n_effective=n_effective,
            updated=updated,
            match_score=float(score),
            elapsed_s=time.perf_counter() - started,
            sensor_weights=sensor_weights,
            diagnostics=diagnostics,
        )


def cloud_covariance(
    poses: np.ndarray, weights: np.ndarray, reference: np.ndarray | None = None
) -> np.ndarray:
    """Weighted covariance (3, 3) of poses (N, 3) about their weighted mean.

    Headings are unwrapped near ``reference`` (3,) (default: the heaviest pose) before the mean
    is taken, so a cloud straddling +-pi has a small heading variance.
    """
    if reference is None:
        reference = poses[int(np.argmax(weights))]
    delta = poses - reference
    delta[:, 2] = wrap_angles(delta[:, 2])
    centred = delta - weights @ delta
    return (centred * weights[:, None]).T @ centred


def subsample(points: np.ndarray, limit: int) -> np.ndarray:
    """At most ``limit`` rows of ``points`` (m, k), evenly spread over the scan (0 = all)."""
    if limit <= 0 or points.shape[0] <= limit:
        return points
    return points[_subsample_index(points.shape[0], limit)]


def normal_space_subsample(points: np.ndarray, limit: int, n_bins: int = 8) -> np.ndarray:
    """At most ``limit`` rows of ``points`` (m, k >= 2, in beam order), the same number from
    each direction of surface normal (Rusinkiewicz and Levoy 2001), so that the few points on
    an end wall or a door recess of a corridor survive (0 = all)."""
    if limit <= 0 or points.shape[0] <= limit:
        return points
    xy = np.ascontiguousarray(points[:, :2], dtype=np.float64)
    return points[normal_space_index(xy, int(limit), int(n_bins))]


@lru_cache(maxsize=256)
def _subsample_index(count: int, limit: int) -> np.ndarray:
    return np.linspace(0, count - 1, limit).round().astype(np.int64)


class IntakeInput:
    """The sensor-input half of :class:`slamcore.engine.protocol.Engine`, for an engine whose
    ``intake`` is a :class:`SensorIntake`: both engines take odometry and IMU the same way."""

    intake: SensorIntake

    @property
    def laser(self) -> LaserSpec | None:
        """The LiDAR (None until the first scan when none was given)."""
        return self.intake.laser

    @property
    def frontend(self):
        """The odometry front-end (:mod:`slamcore.fusion`)."""
        return self.intake.frontend

    def add_odometry(self, odom: Odometry) -> None:
        """Feed a wheel odometry reading; timestamps must not go backwards."""
        self.intake.add_odometry(odom)

    def add_imu(self, imu: ImuSample) -> None:
        """Feed an IMU sample; timestamps must not go backwards."""
        self.intake.add_imu(imu)
