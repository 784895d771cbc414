"""Sensor data model: laser scans, wheel odometry, IMU samples, poses and pose estimates.

Units and frames
----------------
- Lengths in metres, angles in radians, time in seconds (float, any epoch, monotonic per sensor).
- Robot (base) frame: x forward, y left, z up; angles counter-clockwise (CCW) positive.
- World/map frame: the same right-handed convention; ``theta`` is the heading of the robot's
  x axis measured CCW from the world x axis, wrapped to [-pi, pi).
- Laser beam ``i`` points at ``angle_min + i * angle_increment`` in the laser frame.

Validation happens once, at the edge, in the ``create`` constructors and in
:class:`TimestampGuard`. Readings that are NaN, +/-inf, below ``range_min`` or at/above
``range_max`` mean "no return": they are kept in ``ranges`` but :meth:`LaserScan.valid_mask`
excludes them, so they are never taken as obstacles. Negative finite ranges are an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "SensorDataError",
    "Pose2D",
    "LaserSpec",
    "LaserScan",
    "Odometry",
    "ImuSample",
    "PoseEstimate",
    "TimestampGuard",
]


class SensorDataError(ValueError):
    """Invalid sensor data. ``field`` names the offending field, ``value`` holds what was given."""

    def __init__(self, field: str, value: object, message: str) -> None:
        self.field = field
        self.value = value
        self.message = message
        super().__init__(f"{field}: {message} (got {value!r})")


def _finite(name: str, value: float) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise SensorDataError(name, value, "must be a number") from None
    if not math.isfinite(number):
        raise SensorDataError(name, value, "must be finite")
    return number


def _optional_finite(name: str, value: float | None) -> float | None:
    return None if value is None else _finite(name, value)


@dataclass(frozen=True, slots=True)
class Pose2D:
    """A planar pose: position (m) and heading (rad, CCW from the parent frame's x axis)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0

    def as_array(self) -> np.ndarray:
        """Return ``[x, y, theta]`` as float64, shape (3,)."""
        return np.array([self.x, self.y, self.theta], dtype=np.float64)

    @classmethod
    def from_array(cls, values: np.ndarray | tuple[float, float, float]) -> Pose2D:
        return cls(float(values[0]), float(values[1]), float(values[2]))

    def compose(self, other: Pose2D) -> Pose2D:
        """Return ``self (+) other``: ``other`` (given in ``self``'s frame) in the parent frame."""
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            wrap_angle(self.theta + other.theta),
        )

    def inverse(self) -> Pose2D:
        c, s = math.cos(self.theta), math.sin(self.theta)
        return Pose2D(-c * self.x - s * self.y, s * self.x - c * self.y, wrap_angle(-self.theta))

    def between(self, other: Pose2D) -> Pose2D:
        """Return the motion from ``self`` to ``other``, in ``self``'s frame."""
        return self.inverse().compose(other)


def wrap_angle(angle: float) -> float:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, slots=True)
class LaserSpec:
    """Geometry of a 2-D laser scanner and its mounting pose on the robot base.

    ``mount`` is the laser frame's pose in the base frame (x forward, y left, yaw CCW).
    """

    n_beams: int
    angle_min: float
    angle_increment: float
    range_min: float = 0.0
    range_max: float = 30.0
    mount: Pose2D = field(default_factory=Pose2D)

    def __post_init__(self) -> None:
        if int(self.n_beams) < 1:
            raise SensorDataError("n_beams", self.n_beams, "must be at least 1")
        _finite("angle_min", self.angle_min)
        if _finite("angle_increment", self.angle_increment) == 0.0:
            raise SensorDataError("angle_increment", self.angle_increment, "must be non-zero")
        if _finite("range_min", self.range_min) < 0.0:
            raise SensorDataError("range_min", self.range_min, "must be >= 0")
        if _finite("range_max", self.range_max) <= self.range_min:
            raise SensorDataError("range_max", self.range_max, "must be greater than range_min")

    @property
    def angle_max(self) -> float:
        return self.angle_min + (self.n_beams - 1) * self.angle_increment

    def angles(self) -> np.ndarray:
        """Beam angles in the laser frame (rad), float64, shape (n_beams,)."""
        return self.angle_min + self.angle_increment * np.arange(self.n_beams, dtype=np.float64)

    @classmethod
    def from_scan(cls, scan: LaserScan, mount: Pose2D | None = None) -> LaserSpec:
        """The geometry of ``scan`` (beams, angles, ranges), mounted at ``mount`` (default: the
        base origin): how an engine without a configured laser takes it from its first scan."""
        return cls(
            scan.n_beams,
            scan.angle_min,
            scan.angle_increment,
            scan.range_min,
            scan.range_max,
            Pose2D() if mount is None else mount,
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dictionary: the geometry and ``mount`` as ``{"x", "y", "theta"}``."""
        mount = self.mount
        return {
            "n_beams": self.n_beams,
            "angle_min": self.angle_min,
            "angle_increment": self.angle_increment,
            "range_min": self.range_min,
            "range_max": self.range_max,
            "mount": {"x": mount.x, "y": mount.y, "theta": mount.theta},
        }

    @classmethod
    def from_dict(cls, data: dict) -> LaserSpec:
        """Inverse of :meth:`to_dict`; a missing range or mount takes the default, and a mount
        given as a list ``[x, y, theta]`` (checkpoints before December 2026) is accepted too."""
        mount = data.get("mount") or {}
        if isinstance(mount, (list, tuple)):
            mount = dict(zip(("x", "y", "theta"), mount, strict=True))
        return cls(
            n_beams=int(data["n_beams"]),
            angle_min=float(data["angle_min"]),
            angle_increment=float(data["angle_increment"]),
            range_min=float(data.get("range_min", 0.0)),
            range_max=float(data.get("range_max", 30.0)),
            mount=Pose2D(
                float(mount.get("x", 0.0)),
                float(mount.get("y", 0.0)),
                float(mount.get("theta", 0.0)),
            ),
        )

    def check(self, scan: LaserScan) -> None:
        """Raise :class:`SensorDataError` if ``scan`` does not fit this laser."""
        if scan.n_beams != self.n_beams:
            raise SensorDataError(
                "ranges", scan.n_beams, f"wrong beam count: this laser has {self.n_beams} beams"
            )
        if not math.isclose(scan.angle_min, self.angle_min, abs_tol=1e-6):
            raise SensorDataError("angle_min", scan.angle_min, f"laser has {self.angle_min}")
        if not math.isclose(scan.angle_increment, self.angle_increment, abs_tol=1e-7):
            raise SensorDataError(
                "angle_increment", scan.angle_increment, f"laser has {self.angle_increment}"
            )


@dataclass(frozen=True, slots=True, eq=False)
class LaserScan:
    """One 2-D laser scan in the laser frame.

    ``ranges`` is float32, shape (n,), metres. Non-finite or out-of-range values mean "no return".
    Build with :meth:`create`, which validates; the plain constructor trusts its arguments.
    """

    timestamp: float
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray
    intensities: np.ndarray | None = None

    @classmethod
    def create(
        cls,
        timestamp: float,
        ranges: np.ndarray | list[float],
        angle_min: float,
        angle_increment: float,
        range_min: float = 0.0,
        range_max: float = 30.0,
        intensities: np.ndarray | list[float] | None = None,
    ) -> LaserScan:
        """Validate and build a scan. Raises :class:`SensorDataError` naming the bad field."""
        timestamp = _finite("timestamp", timestamp)
        angle_min = _finite("angle_min", angle_min)
        angle_increment = _finite("angle_increment", angle_increment)
        range_min = _finite("range_min", range_min)
        range_max = _finite("range_max", range_max)
        if angle_increment == 0.0:
            raise SensorDataError("angle_increment", angle_increment, "must be non-zero")
        if range_min < 0.0:
            raise SensorDataError("range_min", range_min, "must be >= 0")
        if range_max <= range_min:
            raise SensorDataError("range_max", range_max, "must be greater than range_min")
        try:
            # a copy: the scan is immutable and must not freeze or alias the caller's array
            values = np.array(ranges, dtype=np.float32)
        except (TypeError, ValueError):
            raise SensorDataError("ranges", "...", "must be a list of numbers") from None
        if values.ndim != 1:
            raise SensorDataError("ranges", values.shape, "must be one-dimensional")
        if values.size == 0:
            raise SensorDataError("ranges", 0, "scan has no beams")
        negative = np.flatnonzero(np.isfinite(values) & (values < 0.0))
        if negative.size:
            index = int(negative[0])
            raise SensorDataError(
                f"ranges[{index}]", float(values[index]), "negative range (use NaN for no return)"
            )
        strengths = None
        if intensities is not None:
            strengths = np.asarray(intensities, dtype=np.float32)
            if strengths.shape != values.shape:
                raise SensorDataError(
                    "intensities", strengths.shape, f"must match ranges shape {values.shape}"
                )
        values = np.ascontiguousarray(values)
        values.setflags(write=False)
        return cls(timestamp, angle_min, angle_increment, range_min, range_max, values, strengths)

    @property
    def n_beams(self) -> int:
        return int(self.ranges.shape[0])

    def angles(self) -> np.ndarray:
        """Beam angles in the laser frame (rad), float64, shape (n,)."""
        return self.angle_min + self.angle_increment * np.arange(self.n_beams, dtype=np.float64)

    def valid_mask(self) -> np.ndarray:
        """Boolean mask of beams with a real return: finite and in [range_min, range_max)."""
        r = self.ranges
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r >= self.range_min) & (r < self.range_max)

    def points(self) -> np.ndarray:
        """Cartesian end points of valid beams in the laser frame, float64, shape (m, 2)."""
        mask = self.valid_mask()
        r = self.ranges[mask].astype(np.float64)
        a = self.angles()[mask]
        return np.column_stack((r * np.cos(a), r * np.sin(a)))


@dataclass(frozen=True, slots=True)
class Odometry:
    """Wheel odometry: the base pose in the odometry frame (m, rad), optional velocities.

    ``v`` is forward speed (m/s) and ``omega`` the yaw rate (rad/s), both in the base frame.
    """

    timestamp: float
    x: float
    y: float
    theta: float
    v: float | None = None
    omega: float | None = None

    @classmethod
    def create(
        cls,
        timestamp: float,
        x: float,
        y: float,
        theta: float,
        v: float | None = None,
        omega: float | None = None,
    ) -> Odometry:
        return cls(
            _finite("timestamp", timestamp),
            _finite("x", x),
            _finite("y", y),
            wrap_angle(_finite("theta", theta)),
            _optional_finite("v", v),
            _optional_finite("omega", omega),
        )

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.theta)


@dataclass(frozen=True, slots=True)
class ImuSample:
    """IMU sample: yaw rate ``gyro_z`` (rad/s, CCW), optional accelerations (m/s^2) and yaw (rad).

    ``yaw`` is an absolute heading from the IMU's own orientation filter, when it has one.
    """

    timestamp: float
    gyro_z: float
    accel_x: float | None = None
    accel_y: float | None = None
    yaw: float | None = None

    @classmethod
    def create(
        cls,
        timestamp: float,
        gyro_z: float,
        accel_x: float | None = None,
        accel_y: float | None = None,
        yaw: float | None = None,
    ) -> ImuSample:
        yaw_value = _optional_finite("yaw", yaw)
        return cls(
            _finite("timestamp", timestamp),
            _finite("gyro_z", gyro_z),
            _optional_finite("accel_x", accel_x),
            _optional_finite("accel_y", accel_y),
            None if yaw_value is None else wrap_angle(yaw_value),
        )


@dataclass(slots=True)
class PoseEstimate:
    """What the engine reports for every scan.

    ``covariance`` is 3x3 over (x, y, theta) in m^2 / rad^2, from the particle cloud.
    ``elapsed_s`` is the engine's processing time for the scan. ``sensor_weights`` maps a
    source name (e.g. ``"odometry"``, ``"imu"``, ``"lidar"``) to its reliability in [0, 1].
    """

    timestamp: float
    x: float
    y: float
    theta: float
    covariance: np.ndarray
    n_effective: float
    updated: bool
    match_score: float
    elapsed_s: float
    sensor_weights: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, object] = field(default_factory=dict)

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.theta)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dictionary (covariance flattened row-major to 9 numbers)."""
        return {
            "timestamp": self.timestamp,
            "x": self.x,
            "y": self.y,
            "theta": self.theta,
            "covariance": [float(v) for v in np.asarray(self.covariance).ravel()],
            "n_effective": self.n_effective,
            "updated": self.updated,
            "match_score": self.match_score,
            "elapsed_s": self.elapsed_s,
            "sensor_weights": dict(self.sensor_weights),
            "diagnostics": {k: _jsonable(v) for k, v in self.diagnostics.items()},
        }


def _jsonable(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


class TimestampGuard:
    """Rejects timestamps that go backwards within one sensor stream.

    ``check(sensor, t)`` raises :class:`SensorDataError` when ``t`` is earlier than the newest
    accepted timestamp of ``sensor`` by more than that sensor's tolerance (``tolerances``, else
    ``tolerance_s``); otherwise it records ``t``. A tolerance lets a time-aligning consumer take
    messages that arrive out of order within its window.
    """

    def __init__(
        self, tolerance_s: float = 0.0, tolerances: dict[str, float] | None = None
    ) -> None:
        self.tolerance_s = tolerance_s
        self.tolerances = dict(tolerances or {})
        self._last: dict[str, float] = {}

    def check(self, sensor: str, timestamp: float) -> None:
        last = self._last.get(sensor)
        tolerance = self.tolerances.get(sensor, self.tolerance_s)
        if last is not None and timestamp < last - tolerance:
            raise SensorDataError(
                "timestamp",
                timestamp,
                f"{sensor} timestamp goes backwards (last accepted {last:.6f})",
            )
        self._last[sensor] = timestamp if last is None else max(last, timestamp)

    def last(self, sensor: str) -> float | None:
        return self._last.get(sensor)

    def state_dict(self) -> dict[str, float]:
        """The newest accepted timestamp of each sensor (s), for checkpoints."""
        return dict(self._last)

    def load_state_dict(self, state: dict[str, float]) -> None:
        """Restore what :meth:`state_dict` returned."""
        self._last = {str(sensor): float(t) for sensor, t in state.items()}
