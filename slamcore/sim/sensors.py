"""Sensor models: a 2-D LiDAR, wheel odometry with systematic and random errors, an IMU.

No-return convention of the simulated LiDAR: ``+inf`` means nothing within ``range_max``;
``NaN`` is a dropout (no echo although a surface was there). Both are "no return" for
:meth:`slamcore.types.LaserScan.valid_mask`. Returns closer than ``range_min`` also give NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from slamcore.sim._kernels import cast_rays_skipping, noisy_readings
from slamcore.sim.people import occlude_with_discs
from slamcore.sim.world import World
from slamcore.types import LaserSpec, Pose2D


class NormalDraws:
    """Standard normal draws from ``rng`` in blocks (one call per reading is slow)."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.rng = rng
        self.block = block
        self._values = rng.standard_normal(block)
        self._next = 0

    def take(self) -> float:
        if self._next >= self.block:
            self._values = self.rng.standard_normal(self.block)
            self._next = 0
        self._next += 1
        return float(self._values[self._next - 1])


@dataclass(frozen=True)
class LidarModel:
    """A planar scanning LiDAR.

    Beam ``i`` points at ``angle_min + i * angle_increment`` (rad) in the laser frame, which sits
    at ``mount`` (m, rad) in the robot frame. A reading is the exact distance to the first
    occupied cell plus gaussian noise of std ``range_noise_std + range_noise_fraction * r`` (m).
    Each beam independently drops out (NaN) with probability ``dropout_probability``.

    Without ``sweep_motion`` a scan is instantaneous at its timestamp. With it, the beams are
    measured one after the other while the robot moves, as by a rotating mirror: beam ``i`` at
    ``timestamp - (n_beams - 1 - i) * time_increment``, the timestamp being the end of the
    sweep (when the scan is complete), so scans show the motion distortion of a real scanner.
    """

    name: str
    n_beams: int
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    rate_hz: float
    range_noise_std: float = 0.0
    range_noise_fraction: float = 0.0
    dropout_probability: float = 0.0
    mount: Pose2D = field(default_factory=Pose2D)
    sweep_motion: bool = False

    def __post_init__(self) -> None:
        if self.n_beams < 1:
            raise ValueError(f"n_beams must be at least 1, got {self.n_beams}")
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")
        if not 0.0 <= self.dropout_probability <= 1.0:
            raise ValueError(
                f"dropout_probability must be in [0, 1], got {self.dropout_probability}"
            )
        if self.range_noise_std < 0.0 or self.range_noise_fraction < 0.0:
            raise ValueError("range noise must be >= 0")
        _ = self.spec  # LaserSpec validates the geometry

    @property
    def spec(self) -> LaserSpec:
        return LaserSpec(
            self.n_beams,
            self.angle_min,
            self.angle_increment,
            self.range_min,
            self.range_max,
            self.mount,
        )

    @property
    def field_of_view(self) -> float:
        """Angle (rad) between the first and the last beam."""
        return (self.n_beams - 1) * abs(self.angle_increment)

    def with_(self, **changes) -> LidarModel:
        """A copy with some fields changed (``n_beams=..., range_noise_std=...``)."""
        return replace(self, **changes)

    @property
    def time_increment(self) -> float:
        """Time (s) between beams: the mirror turns one revolution per scan period."""
        return abs(self.angle_increment) / (2.0 * math.pi * self.rate_hz)

    def true_ranges(
        self,
        world: World,
        base_pose: np.ndarray,
        discs: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Exact ranges (m, float64 (n,)); inf = nothing hit.

        ``base_pose`` is the base's (x, y, theta), shape (3,), or one pose per beam, (n, 3).
        ``discs`` are moving obstacles not in the world grid: ``(centres (P, 2), radii (P,))``.
        """
        poses = np.asarray(base_pose, dtype=np.float64)
        theta = poses[..., 2]
        c, s = np.cos(theta), np.sin(theta)
        m = self.mount
        n = self.n_beams
        xs = np.ascontiguousarray(np.broadcast_to(poses[..., 0] + c * m.x - s * m.y, (n,)))
        ys = np.ascontiguousarray(np.broadcast_to(poses[..., 1] + s * m.x + c * m.y, (n,)))
        angles = theta + m.theta + self.spec.angles()
        out = np.empty(n, dtype=np.float64)
        cast_rays_skipping(
            world.occupied,
            world.ray_clearance(),
            world.origin[0],
            world.origin[1],
            world.resolution,
            xs,
            ys,
            angles,
            self.range_max,
            out,
        )
        if discs is not None and len(discs[0]):
            occlude_with_discs(xs, ys, angles, discs[0], discs[1], out)
            out[out > self.range_max] = np.inf
        return out

    def measure(self, true_ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy float32 readings from exact ranges: noise, dropouts (NaN), range limits."""
        n = true_ranges.shape[0]
        noise = rng.standard_normal(n)
        uniform = rng.random(n)
        out = np.empty(n, dtype=np.float32)
        noisy_readings(
            np.ascontiguousarray(true_ranges, dtype=np.float64),
            noise,
            uniform,
            self.range_noise_std,
            self.range_noise_fraction,
            self.dropout_probability,
            self.range_min,
            self.range_max,
            out,
        )
        return out


_DEG = math.pi / 180.0

#: LiDAR presets. ``sick_lms`` matches the CARMEN datasets (180 beams, 1 deg, -90 deg first).
LIDAR_PRESETS: dict[str, LidarModel] = {
    "tim781": LidarModel(
        name="tim781",
        n_beams=811,
        angle_min=-135.0 * _DEG,
        angle_increment=_DEG / 3.0,
        range_min=0.05,
        range_max=25.0,
        rate_hz=15.0,
        range_noise_std=0.02,
        dropout_probability=0.005,
        mount=Pose2D(0.20, 0.0, 0.0),
    ),
    "rplidar_a1": LidarModel(
        name="rplidar_a1",
        n_beams=360,
        angle_min=-math.pi,
        angle_increment=_DEG,
        range_min=0.15,
        range_max=12.0,
        rate_hz=5.5,
        range_noise_std=0.005,
        range_noise_fraction=0.01,
        dropout_probability=0.01,
        mount=Pose2D(0.0, 0.0, 0.0),
    ),
    "sick_lms": LidarModel(
        name="sick_lms",
        n_beams=180,
        angle_min=-90.0 * _DEG,
        angle_increment=_DEG,
        range_min=0.0,
        range_max=80.0,
        rate_hz=10.0,
        range_noise_std=0.01,
        dropout_probability=0.002,
        mount=Pose2D(0.0, 0.0, 0.0),
    ),
}


@dataclass(frozen=True)
class OdometryNoise:
    """Differential-drive wheel odometry errors.

    Systematic (Borenstein's UMBmark error types):
    - ``wheel_radius_error``: the odometry's nominal wheel radius is this fraction larger than
      the true one, so distances read long by that fraction.
    - ``wheel_radius_mismatch``: the right wheel reads this fraction more than the left (half
      each way), which bends straight lines.
    - ``track_width_error``: the nominal track width is this fraction larger than the true
      ``track_width``, so turns read short.

    Random, per odometry interval, growing with the square root of the motion (a random walk):
    distance std ``translation_noise * sqrt(|d|)`` (m), heading std
    ``sqrt(rotation_noise^2 |dtheta| + rotation_per_distance^2 |d|)`` (rad).

    Wheel slip: events arrive as a Poisson process at ``slip_rate_per_min`` per minute of
    simulated time; each lasts ``slip_duration_s`` (uniform in the range) and makes one wheel
    (left or right, equally likely) read ``1 + f`` times its true travel, ``f`` uniform in
    ``slip_fraction``. ``slip_rate_per_min = 0`` (the default) means no slip.
    """

    wheel_radius_error: float = 0.01
    wheel_radius_mismatch: float = 0.002
    track_width_error: float = 0.02
    track_width: float = 0.45
    translation_noise: float = 0.01
    rotation_noise: float = 0.02
    rotation_per_distance: float = 0.005
    slip_rate_per_min: float = 0.0
    slip_duration_s: tuple[float, float] = (0.3, 1.0)
    slip_fraction: tuple[float, float] = (0.1, 0.4)

    @classmethod
    def perfect(cls) -> OdometryNoise:
        """Odometry that reports the true motion exactly."""
        return cls(0.0, 0.0, 0.0, 0.45, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SlipEvent:
    """One wheel-slip event: time span (s), wheel (``"left"``/``"right"``), over-read fraction."""

    start: float
    end: float
    wheel: str
    fraction: float


class WheelOdometry:
    """Integrates measured wheel travel into an odometry pose (x, y, theta)."""

    def __init__(
        self, noise: OdometryNoise, origin: np.ndarray, rng: np.random.Generator, t0: float
    ) -> None:
        self.noise = noise
        self.pose = np.asarray(origin, dtype=np.float64).copy()
        self.rng = rng
        self.normals = NormalDraws(rng)
        self.slip_events: list[SlipEvent] = []
        self._next_slip = self._draw_next_slip(t0)

    def _draw_next_slip(self, after: float) -> float:
        rate = self.noise.slip_rate_per_min / 60.0
        return math.inf if rate <= 0.0 else after + float(self.rng.exponential(1.0 / rate))

    def _slip_factors(self, t0: float, t1: float) -> tuple[float, float]:
        """Encoder over-read factors (right, left) for an interval, scaled by its slip overlap."""
        while self._next_slip <= t1:
            start = self._next_slip
            duration = float(self.rng.uniform(*self.noise.slip_duration_s))
            wheel = "right" if self.rng.random() < 0.5 else "left"
            fraction = float(self.rng.uniform(*self.noise.slip_fraction))
            self.slip_events.append(SlipEvent(start, start + duration, wheel, fraction))
            self._next_slip = self._draw_next_slip(start + duration)
        right = left = 1.0
        span = t1 - t0
        for event in self.slip_events[-3:]:
            overlap = min(t1, event.end) - max(t0, event.start)
            if overlap > 0.0 and span > 0.0:
                extra = event.fraction * overlap / span
                if event.wheel == "right":
                    right += extra
                else:
                    left += extra
        return right, left

    def advance(self, distance: float, turn: float, t0: float, t1: float) -> tuple[float, float]:
        """Apply a true motion (``distance`` m along the path, ``turn`` rad) over [t0, t1].

        Returns the measured ``(distance, turn)`` and updates :attr:`pose`.
        """
        n = self.noise
        half_track = n.track_width / 2.0
        right_true = distance + turn * half_track
        left_true = distance - turn * half_track
        slip_right, slip_left = self._slip_factors(t0, t1)
        scale = 1.0 + n.wheel_radius_error
        right = right_true * scale * (1.0 + n.wheel_radius_mismatch / 2.0) * slip_right
        left = left_true * scale * (1.0 - n.wheel_radius_mismatch / 2.0) * slip_left
        measured_distance = (right + left) / 2.0
        measured_turn = (right - left) / (n.track_width * (1.0 + n.track_width_error))
        if distance != 0.0 or turn != 0.0:
            measured_distance += (
                n.translation_noise * math.sqrt(abs(distance)) * self.normals.take()
            )
            measured_turn += (
                math.sqrt(
                    n.rotation_noise**2 * abs(turn) + n.rotation_per_distance**2 * abs(distance)
                )
                * self.normals.take()
            )
        heading = self.pose[2] + measured_turn / 2.0
        self.pose[0] += measured_distance * math.cos(heading)
        self.pose[1] += measured_distance * math.sin(heading)
        self.pose[2] = (self.pose[2] + measured_turn + math.pi) % (2.0 * math.pi) - math.pi
        return measured_distance, measured_turn


@dataclass(frozen=True)
class ImuNoise:
    """A MEMS IMU at ``rate_hz``.

    Gyro z: true yaw rate times ``1 + gyro_scale_error`` + bias + white noise. The bias starts
    at ``gyro_bias`` (rad/s) and
    random-walks with ``gyro_bias_walk`` (rad/s/sqrt(s)); the white noise has density
    ``gyro_noise_density`` (rad/s/sqrt(Hz)), i.e. per-sample std ``density * sqrt(rate_hz)``.
    Accelerometer (when ``accelerometer``): body-frame x (dv/dt) and y (centripetal v*omega),
    gravity-free on a level floor, plus ``accel_bias`` (m/s^2) and white noise of density
    ``accel_noise_density`` (m/s^2/sqrt(Hz)).
    Yaw: ``"none"``; ``"integrated"``: the integral of the measured gyro from the true start
    heading (drifts with the bias, like a gyro-only AHRS); ``"absolute"``: true yaw plus white
    noise of std ``yaw_noise`` (rad), like a magnetometer-aided AHRS.
    """

    rate_hz: float = 100.0
    gyro_bias: float = 0.002
    gyro_bias_walk: float = 1.0e-4
    gyro_noise_density: float = 2.0e-4
    accelerometer: bool = True
    accel_bias: tuple[float, float] = (0.02, -0.01)
    accel_noise_density: float = 2.0e-3
    yaw: str = "none"
    yaw_noise: float = 0.01
    gyro_scale_error: float = 0.0

    def __post_init__(self) -> None:
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")
        if self.yaw not in ("none", "integrated", "absolute"):
            raise ValueError(f"yaw must be 'none', 'integrated' or 'absolute', got {self.yaw!r}")

    @classmethod
    def perfect(cls, rate_hz: float = 100.0) -> ImuNoise:
        return cls(rate_hz, 0.0, 0.0, 0.0, True, (0.0, 0.0), 0.0, "absolute", 0.0)


class Imu:
    """Stateful IMU simulation (bias random walk, integrated yaw)."""

    def __init__(self, noise: ImuNoise, start_yaw: float, rng: np.random.Generator) -> None:
        self.noise = noise
        self.normals = NormalDraws(rng)
        self.bias = noise.gyro_bias
        self.yaw = start_yaw
        self.dt = 1.0 / noise.rate_hz

    def measure(self, yaw_rate: float, accel: float, speed: float, true_yaw: float):
        """Return ``(gyro_z, accel_x, accel_y, yaw)``; accelerations/yaw may be None."""
        n = self.noise
        draw = self.normals.take
        self.bias += n.gyro_bias_walk * math.sqrt(self.dt) * draw()
        gyro = (
            yaw_rate * (1.0 + n.gyro_scale_error)
            + self.bias
            + n.gyro_noise_density * math.sqrt(n.rate_hz) * draw()
        )
        self.yaw += gyro * self.dt
        accel_x = accel_y = yaw = None
        if n.accelerometer:
            sigma = n.accel_noise_density * math.sqrt(n.rate_hz)
            accel_x = accel + n.accel_bias[0] + sigma * draw()
            accel_y = speed * yaw_rate + n.accel_bias[1] + sigma * draw()
        if n.yaw == "integrated":
            yaw = self.yaw = (self.yaw + math.pi) % (2.0 * math.pi) - math.pi
        elif n.yaw == "absolute":
            yaw = (true_yaw + n.yaw_noise * draw() + math.pi) % (2.0 * math.pi) - math.pi
        return gyro, accel_x, accel_y, yaw
