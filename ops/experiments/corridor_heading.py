"""Heading drift along the `corridor` world's first leg, and a scan match at a corridor's end.

Usage (from the repository root)::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/corridor_heading.py \\
        [--odometry perfect|default] [--seconds 75] [--config '{"matcher": {...}}']
    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/corridor_heading.py \\
        --isolated [--config '{"matcher": {"degenerate_ratio": 0.05}}']

The drive (simulator seed 2, TiM781, 30 particles): at every 8th filter update it prints the
heading error of the reported pose, of the best particle, and the mean and spread of the
particle cloud's heading errors, with the best particle's lateral error. ``perfect`` odometry
has no error at all, so any drift is the filter's own.

``--isolated``: a straight 2.5 m corridor mapped from exact poses every 0.5 m up to x = 20 m;
one scan matched from the true pose and from 5 cm / 0.01 rad off, at x = 10, 20 and 20.5 m;
prints where each match ends relative to the truth (x is along the corridor).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from slamcore.engine.build import build_engine, make_matcher
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.engine.tilemap import TiledMapSet
from slamcore.geometry import wrap_angles
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world
from slamcore.sim.odometry import OdometryNoise

PERFECT = OdometryNoise(
    wheel_radius_error=0.0, wheel_radius_mismatch=0.0, track_width_error=0.0,
    translation_noise=0.0, rotation_noise=0.0, rotation_per_distance=0.0,
)  # fmt: skip
WALLS = np.array([(-5.0, 0.0, 70.0, 0.0), (-5.0, 2.5, 70.0, 2.5), (-5.0, 0.0, -5.0, 2.5)])
ANGLES = -2.356 + np.arange(811) * np.radians(1.0 / 3.0)


def drive(config: EngineConfig, odometry: str, seconds: float) -> None:
    noise = PERFECT if odometry == "perfect" else OdometryNoise()
    sim = Simulator(make_world("corridor"), lidar=LIDAR_PRESETS["tim781"], odometry=noise, seed=2)
    engine = build_engine(config, sim.laser_spec, 2)
    updates = 0
    for event in sim.stream(duration_s=seconds):
        estimate = feed(engine, event.message)
        if event.kind != "scan" or not estimate.updated:
            continue
        updates += 1
        if updates % 8:
            continue
        truth = event.true_pose
        poses = engine.particle_set.poses
        best = poses[engine.particle_set.best()]
        cloud = np.degrees(wrap_angles(poses[:, 2] - truth.theta))
        heading = np.degrees(
            wrap_angles(np.array([estimate.theta - truth.theta, best[2] - truth.theta]))
        )
        print(
            f"x {truth.x:6.2f} m: heading error {heading[0]:+.2f} deg, best particle "
            f"{heading[1]:+.2f}, cloud mean "
            f"{cloud.mean():+.2f} sd {cloud.std():.2f}; best lateral {best[1] - truth.y:+.3f} m"
        )


def _ranges(pose: np.ndarray, max_range: float = 25.0) -> np.ndarray:
    """Exact ranges from ``pose`` against WALLS (inf: no return)."""
    x, y, th = pose
    a = th + ANGLES
    dx, dy = np.cos(a)[:, None], np.sin(a)[:, None]
    x0, y0, x1, y1 = (WALLS[:, i][None, :] for i in range(4))
    ex, ey = x1 - x0, y1 - y0
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((x0 - x) * ey - (y0 - y) * ex) / den
        u = ((x0 - x) * dy - (y0 - y) * dx) / den
    hit = (np.abs(den) > 1e-12) & (t > 0) & (u >= 0) & (u <= 1)
    r = np.where(hit, t, np.inf).min(axis=1)
    r[r >= max_range] = np.inf
    return r


def isolated(config: EngineConfig) -> None:
    maps = TiledMapSet(1, config.map.resolution, config.map.tile_size)
    for x in np.arange(0.0, 20.01, 0.5):
        pose = np.array([x, 1.25, 0.0])
        r = _ranges(pose)
        maps.insert_scans(pose[None], np.where(np.isfinite(r), r, 25.0).astype(np.float32),
                          ANGLES, 0.05, 25.0, 0.0)  # fmt: skip
    matcher = make_matcher(config)
    for x in (10.0, 20.0, 20.5):
        truth = np.array([x, 1.25, 0.0])
        r = _ranges(truth)
        ok = np.isfinite(r)
        points = np.column_stack((r[ok] * np.cos(ANGLES[ok]), r[ok] * np.sin(ANGLES[ok])))
        for offset in (np.zeros(3), np.array([0.0, 0.05, 0.01])):
            moved = matcher.match(maps, 0, truth + offset, points).pose - truth
            print(f"x {x:4.1f} m, start {offset}: match - truth = {np.round(moved, 4)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--odometry", choices=["perfect", "default"], default="perfect")
    parser.add_argument("--seconds", type=float, default=75.0)
    parser.add_argument("--config", default="{}", help="JSON engine config overrides")
    parser.add_argument("--isolated", action="store_true")
    args = parser.parse_args()
    config = EngineConfig().with_overrides({"filter": {"particles": 30}})
    config = config.with_overrides(json.loads(args.config))
    if args.isolated:
        isolated(config)
    else:
        drive(config, args.odometry, args.seconds)


if __name__ == "__main__":
    main()
