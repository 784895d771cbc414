"""Spatial registration: the laser mount on the base and its online refinement.

The online estimator solves the SE(2) hand-eye problem ``A_i X = X B_i`` in least squares, with
``A_i`` the base motion between two scans (from odometry) and ``B_i`` the laser's own motion
(from ICP of the raw laser-frame points). Rotations of A and B are equal in the plane, so the
mount yaw comes from the translations and the mount offset needs turning motion:

    (R_A - I) t_X - R_X t_B = -t_A,   R_X = [[c, -s], [s, c]]

is linear in ``(t_x, t_y, c, s)``; the yaw is ``atan2(s, c)`` and ``t_X`` is solved again with
that yaw held fixed.

Notes
-----
Multi-sensor fusion system paper (file 001), sections 2.2-2.3: extrinsic parameters refined
online from the data stream. The linear SE(2) formulation follows the planar hand-eye
calibration of odometry and exteroceptive sensors (Censi, Franchi, Marchionni & Oriolo 2013).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from slamcore.fusion.config import ExtrinsicsConfig
from slamcore.geometry import compose, inverse
from slamcore.types import LaserSpec, Pose2D

__all__ = ["resolve_laser_mount", "MountEstimator", "laser_increment"]

MIN_TRANSLATION = 0.05  # m: pairs with less motion carry no information on the yaw
MIN_CONDITION = 1e-3  # smallest singular value ratio accepted for the offset sub-problem


def resolve_laser_mount(config: ExtrinsicsConfig, laser: LaserSpec | None) -> Pose2D:
    """The configured laser mount, else ``LaserSpec.mount``, else the identity."""
    if config.laser_mount is not None:
        return Pose2D(*config.laser_mount)
    return laser.mount if laser is not None else Pose2D()


def laser_increment(base_increment: np.ndarray, mount: Pose2D) -> np.ndarray:
    """Convert a base-frame motion to the laser frame: ``M^-1 (+) B (+) M``."""
    m = mount.as_array()
    return compose(compose(inverse(m), base_increment), m)


class MountEstimator:
    """Sliding-window least-squares estimate of the laser mount (x, y, yaw) on the base."""

    def __init__(self, config: ExtrinsicsConfig) -> None:
        self.config = config
        self.pairs: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=config.max_samples)
        self.rotation_pairs = 0

    def add(self, base_motion: np.ndarray, laser_motion: np.ndarray) -> bool:
        """Add a pair of simultaneous increments (3,) each; False when it carries no information."""
        base_motion = np.asarray(base_motion, dtype=np.float64)
        laser_motion = np.asarray(laser_motion, dtype=np.float64)
        turning = abs(base_motion[2]) >= self.config.min_rotation
        moving = math.hypot(base_motion[0], base_motion[1]) >= MIN_TRANSLATION
        if not (turning or moving):
            return False
        self.pairs.append((base_motion, laser_motion))
        return True

    def state_dict(self) -> dict[str, object]:
        """The window of increment pairs, (n, 2, 3): base motion, laser motion."""
        pairs = np.array([np.stack(pair) for pair in self.pairs], dtype=np.float64)
        return {"pairs": pairs.reshape(-1, 2, 3), "rotation_pairs": self.rotation_pairs}

    def load_state_dict(self, state: dict[str, object]) -> None:
        pairs = np.asarray(state["pairs"], dtype=np.float64).reshape(-1, 2, 3)
        self.pairs = deque(
            ((row[0].copy(), row[1].copy()) for row in pairs), maxlen=self.config.max_samples
        )
        self.rotation_pairs = int(state["rotation_pairs"])

    def estimate(self) -> Pose2D | None:
        """Least-squares mount, or None before ``min_samples`` informative pairs."""
        if len(self.pairs) < self.config.min_samples:
            return None
        a = np.array([p[0] for p in self.pairs])
        b = np.array([p[1] for p in self.pairs])
        ca, sa = np.cos(a[:, 2]), np.sin(a[:, 2])
        n = a.shape[0]
        rows = np.zeros((2 * n, 4))
        rhs = np.empty(2 * n)
        rows[0::2] = np.column_stack((ca - 1.0, -sa, -b[:, 0], b[:, 1]))
        rows[1::2] = np.column_stack((sa, ca - 1.0, -b[:, 1], -b[:, 0]))
        rhs[0::2], rhs[1::2] = -a[:, 0], -a[:, 1]
        solution, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
        if math.hypot(solution[2], solution[3]) < 1e-6:
            return None
        yaw = math.atan2(solution[3], solution[2])
        # Offset with the yaw fixed: (R_A - I) t_X = R_X t_B - t_A.
        c, s = math.cos(yaw), math.sin(yaw)
        rot_b = np.column_stack((c * b[:, 0] - s * b[:, 1], s * b[:, 0] + c * b[:, 1]))
        lhs = np.zeros((2 * n, 2))
        lhs[0::2] = np.column_stack((ca - 1.0, -sa))
        lhs[1::2] = np.column_stack((sa, ca - 1.0))
        target = (rot_b - a[:, :2]).ravel()
        singular = np.linalg.svd(lhs, compute_uv=False)
        if singular[-1] < MIN_CONDITION * math.sqrt(n):
            return None
        offset, *_ = np.linalg.lstsq(lhs, target, rcond=None)
        return Pose2D(float(offset[0]), float(offset[1]), yaw)
