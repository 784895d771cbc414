"""A small exact world for engine tests: walls as segments, analytic ray casting, noisy odometry.

Independent of the simulator package so that the engine tests stay self-contained and fast.
"""

from __future__ import annotations

import numpy as np

from slamcore.geometry import compose, wrap_angles
from slamcore.types import LaserScan, LaserSpec, Odometry

LASER = LaserSpec(n_beams=181, angle_min=-np.pi / 2, angle_increment=np.pi / 180, range_max=20.0)


def room_segments() -> np.ndarray:
    """Segments (k, 4) x0 y0 x1 y1: a 12 x 8 m room with a pillar, a box and a wall stub."""
    walls = [
        (-2, -2, 10, -2), (10, -2, 10, 6), (10, 6, -2, 6), (-2, 6, -2, -2),
        (3, 1.5, 3.6, 1.5), (3.6, 1.5, 3.6, 2.1), (3.6, 2.1, 3, 2.1), (3, 2.1, 3, 1.5),
        (6, 4, 8, 4), (8, 4, 8, 4.5), (-2, 3, 0.5, 3), (7, -2, 7, -0.5),
    ]  # fmt: skip
    return np.array(walls, dtype=np.float64)


def cast(pose: np.ndarray, segments: np.ndarray, laser: LaserSpec = LASER) -> np.ndarray:
    """Exact ranges (n,) from ``pose`` (3,); inf where no wall is within range_max."""
    angles = pose[2] + laser.angles()
    d = np.column_stack((np.cos(angles), np.sin(angles)))  # (n, 2)
    p = segments[:, :2]
    e = segments[:, 2:] - p  # (k, 2)
    w = p - pose[:2]  # (k, 2)
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[None, :, 0] * e[None, :, 1] - w[None, :, 1] * e[None, :, 0]) / denom
        s = (w[None, :, 0] * d[:, None, 1] - w[None, :, 1] * d[:, None, 0]) / denom
    hit = (t > 0) & (s >= 0) & (s <= 1) & np.isfinite(t)
    ranges = np.where(hit, t, np.inf).min(axis=1)
    ranges[ranges >= laser.range_max] = np.inf
    return ranges


def route(n_steps: int = 60) -> np.ndarray:
    """True poses (n, 3): a loop around the room's centre, ~0.25 m and a few degrees apart."""
    t = np.linspace(0.0, 2.0 * np.pi, n_steps, endpoint=False)
    x = 4.0 + 3.0 * np.cos(t)
    y = 2.0 + 2.2 * np.sin(t)
    heading = np.arctan2(np.gradient(y), np.gradient(x))
    return np.column_stack((x, y, heading))


def noisy_odometry(truth: np.ndarray, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """Odometry poses (n, 3) from true poses with seeded per-step noise and a heading bias."""
    rng = np.random.default_rng(seed)
    odom = [np.zeros(3)]
    for a, b in zip(truth[:-1], truth[1:], strict=True):
        c, s = np.cos(a[2]), np.sin(a[2])
        dx, dy = b[0] - a[0], b[1] - a[1]
        step = np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angles(b[2] - a[2])])
        distance = np.hypot(step[0], step[1])
        step = step + rng.normal(0, 1, 3) * scale * np.array([0.02, 0.02, 0.01]) * distance
        step[2] += scale * 0.01 * distance
        odom.append(compose(odom[-1], step))
    return np.array(odom)


def stream(n_steps: int = 60, seed: int = 0, noise: float = 1.0, dt: float = 0.5):
    """Yield ``("odom", Odometry)`` and ``("scan", LaserScan)`` events of the loop."""
    truth = route(n_steps)
    odom = noisy_odometry(truth, seed, noise)
    segments = room_segments()
    rng = np.random.default_rng(seed + 1000)
    for i in range(n_steps):
        t = 100.0 + i * dt
        yield "odom", Odometry.create(t, *odom[i])
        ranges = cast(truth[i], segments)
        ranges = ranges + rng.normal(0, 0.01, ranges.shape)
        yield (
            "scan",
            LaserScan.create(
                t, ranges, LASER.angle_min, LASER.angle_increment, 0.0, LASER.range_max
            ),
        )


def feed(engine, events) -> list:
    """Feed events to ``engine``; return the pose estimates of the scans."""
    from slamcore.engine.protocol import feed as feed_message

    estimates = []
    for _, message in events:
        estimate = feed_message(engine, message)
        if estimate is not None:
            estimates.append(estimate)
    return estimates


def truth_in_odometry_frame(truth: np.ndarray) -> np.ndarray:
    """True poses expressed in the frame whose origin is the first odometry pose (0, 0, 0)."""
    from slamcore.geometry import inverse

    return compose(inverse(truth[0]), truth)
