"""A 2-D scanning LiDAR: geometry, presets, exact ranges, noise and dropouts.

No-return convention of the simulated LiDAR: ``+inf`` means nothing within ``range_max``;
``NaN`` is a dropout (no echo although a surface was there). Both are "no return" for
:meth:`slamcore.types.LaserScan.valid_mask`. Returns closer than ``range_min`` also give NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from slamcore.sim._kernels import cast_rays_skipping, noisy_readings, occlude_with_discs
from slamcore.sim.world import World
from slamcore.types import LaserSpec, Pose2D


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
    n_beams: int  # >= 1
    angle_min: float  # rad, first beam, laser frame (CCW from the laser's x axis)
    angle_increment: float  # rad between beams, non-zero
    range_min: float  # m; closer readings are NaN
    range_max: float  # m, > range_min; nothing within it reads +inf
    rate_hz: float  # scans per second, > 0
    range_noise_std: float = 0.0  # m, >= 0
    range_noise_fraction: float = 0.0  # of the range, >= 0
    dropout_probability: float = 0.0  # per beam, in [0, 1]
    mount: Pose2D = field(default_factory=Pose2D)  # laser pose in the base frame (m, rad)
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
