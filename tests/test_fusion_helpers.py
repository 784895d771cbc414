"""Synthetic scenes for the fusion tests: exact ray casting against wall segments.

The helpers here are imported by the other fusion tests; the tests in this file check the
helpers themselves, so that a wrong scene cannot make a fusion test pass.
"""

from __future__ import annotations

import math

import numpy as np

from slamcore.types import LaserScan, LaserSpec, Pose2D

# An L-shaped ward room with furniture: enough corners and no symmetry.
WARD = [
    ((-5.0, -3.0), (6.0, -3.0)),
    ((6.0, -3.0), (6.0, 1.0)),
    ((6.0, 1.0), (2.0, 1.0)),
    ((2.0, 1.0), (2.0, 4.0)),
    ((2.0, 4.0), (-5.0, 4.0)),
    ((-5.0, 4.0), (-5.0, -3.0)),
    ((1.0, -1.0), (1.8, -1.0)),
    ((1.8, -1.0), (1.8, -0.4)),
    ((1.8, -0.4), (1.0, -0.4)),
    ((1.0, -0.4), (1.0, -1.0)),
    ((-3.0, 1.5), (-2.2, 2.3)),
    ((-2.2, 2.3), (-3.0, 3.1)),
    ((-3.0, 3.1), (-3.8, 2.3)),
    ((-3.8, 2.3), (-3.0, 1.5)),
    ((4.0, -2.0), (4.6, -2.0)),
    ((4.6, -2.0), (4.6, -1.2)),
    ((4.6, -1.2), (4.0, -1.2)),
    ((4.0, -1.2), (4.0, -2.0)),
]

# A long featureless corridor (degenerate along x).
CORRIDOR = [((-30.0, -1.0), (30.0, -1.0)), ((-30.0, 1.0), (30.0, 1.0))]


def cast(segments, origin: np.ndarray, angles: np.ndarray, range_max: float) -> np.ndarray:
    """Exact ranges from ``origin`` (x, y) along world ``angles``; inf where nothing is hit."""
    d = np.column_stack((np.cos(angles), np.sin(angles)))
    best = np.full(angles.shape[0], np.inf)
    for (x1, y1), (x2, y2) in segments:
        e = np.array([x2 - x1, y2 - y1])
        o = np.array([x1 - origin[0], y1 - origin[1]])
        den = -d[:, 0] * e[1] + d[:, 1] * e[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (-o[0] * e[1] + o[1] * e[0]) / den
            u = (d[:, 0] * o[1] - d[:, 1] * o[0]) / den
        hit = np.isfinite(t) & (t > 0) & (u >= 0) & (u <= 1) & (t < best)
        best = np.where(hit, t, best)
    best[best >= range_max] = np.inf
    return best


def make_laser(n_beams: int = 720, mount: Pose2D | None = None, range_max: float = 20.0):
    fov = 2.0 * math.pi * (n_beams - 1) / n_beams
    return LaserSpec(n_beams, -fov / 2, fov / (n_beams - 1), 0.05, range_max, mount or Pose2D())


def scan_at(
    base_pose,
    laser: LaserSpec,
    timestamp: float = 0.0,
    segments=WARD,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> LaserScan:
    """The scan a laser mounted at ``laser.mount`` sees from ``base_pose`` (x, y, theta)."""
    base = Pose2D.from_array(base_pose)
    sensor = base.compose(laser.mount)
    angles = sensor.theta + laser.angles()
    ranges = cast(segments, np.array([sensor.x, sensor.y]), angles, laser.range_max)
    if noise > 0.0:
        rng = rng or np.random.default_rng(0)
        ranges = np.abs(ranges + rng.normal(0.0, noise, ranges.shape))
    return LaserScan.create(
        timestamp, ranges, laser.angle_min, laser.angle_increment, laser.range_min, laser.range_max
    )


def test_cast_hits_the_walls_of_the_ward_at_exact_distances() -> None:
    angles = np.array([0.0, math.pi / 2, math.pi, -math.pi / 2])
    ranges = cast(WARD, np.array([0.0, 0.0]), angles, 30.0)
    # East: the box's west face at x=1 is not on the x axis (box spans y -1..-0.4): wall x=6.
    np.testing.assert_allclose(ranges, [6.0, 4.0, 5.0, 3.0])


def test_cast_reports_no_return_beyond_range_max() -> None:
    ranges = cast(CORRIDOR, np.array([0.0, 0.0]), np.array([0.0, math.pi / 2]), 20.0)
    assert np.isinf(ranges[0]) and ranges[1] == 1.0


def test_scan_at_applies_the_laser_mount() -> None:
    laser = make_laser(360, Pose2D(0.5, 0.0, 0.0))
    scan = scan_at((0.0, 0.0, 0.0), laser)
    forward = int(np.argmin(np.abs(laser.angles())))
    assert abs(scan.ranges[forward] - 5.5) < 1e-3


def drive(duration: float, rate: float, speed, turn, start=(0.0, 0.0, 0.0)):
    """Exact poses of a unicycle at ``rate`` Hz; ``speed(t)`` m/s and ``turn(t)`` rad/s.

    Returns ``times (n,)``, ``poses (n, 3)``, ``v (n,)``, ``omega (n,)``; each step integrates
    the arc of the velocities at its start exactly.
    """
    n = int(round(duration * rate)) + 1
    times = np.arange(n) / rate
    poses = np.zeros((n, 3))
    poses[0] = start
    v = np.array([speed(t) for t in times], dtype=float)
    w = np.array([turn(t) for t in times], dtype=float)
    dt = 1.0 / rate
    for k in range(1, n):
        x, y, th = poses[k - 1]
        vk, wk = v[k - 1], w[k - 1]
        if abs(wk) < 1e-12:
            poses[k] = (x + vk * dt * math.cos(th), y + vk * dt * math.sin(th), th)
        else:
            th1 = th + wk * dt
            poses[k] = (
                x + vk / wk * (math.sin(th1) - math.sin(th)),
                y - vk / wk * (math.cos(th1) - math.cos(th)),
                th1,
            )
    poses[:, 2] = (poses[:, 2] + math.pi) % (2 * math.pi) - math.pi
    return times, poses, v, w


def test_drive_integrates_a_full_circle_back_to_the_start() -> None:
    times, poses, _, _ = drive(6.0, 100.0, lambda t: 1.0, lambda t: 2 * math.pi / 6.0)
    np.testing.assert_allclose(poses[-1], poses[0], atol=1e-9)
