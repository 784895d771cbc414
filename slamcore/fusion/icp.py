"""Point-to-point ICP scan registration with an optional corner-feature initial guess.

Notes
-----
Multi-sensor fusion system paper (file 001), section 2.5, eqs. 2-1 to 2-3: nearest neighbours,
distance outlier rejection, closed-form SVD step, convergence on the change of R and t or on the
iteration limit, and feature points (corners) for the initial transform under large rotations
or offsets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.fusion import _icp_kernels as K
from slamcore.fusion.config import IcpConfig
from slamcore.geometry import transform_points
from slamcore.types import LaserScan, Pose2D

__all__ = ["PreparedScan", "IcpResult", "prepare_scan", "prepare_points", "register"]

NORMAL_SPAN = 0.1  # m between the neighbours that define a point's normal
MAX_JUMP = 0.3  # m between consecutive returns beyond which a surface is broken
SMOOTHING_HALF_WIDTH = 0  # scan-order neighbours each side averaged into a surface point
CORNER_SPAN = 0.25  # m of straight wall on each side of a corner
CORNER_MIN_ANGLE = math.radians(45.0)
CORNER_MAX_ANGLE = math.radians(135.0)
CORNER_STRAIGHTNESS = 0.15  # midpoint deviation / span for a side to count as straight
CORNER_POSITION_TOLERANCE = 0.2  # m
CORNER_ANGLE_TOLERANCE = math.radians(15.0)
CORNER_HYPOTHESES = 8
MIN_INLIER_RATIO = 0.3  # share of source points within the final gate for a usable result
DEGENERACY_RATIO = 0.05  # smaller/larger eigenvalue of the normal matrix below which ICP slides


@dataclass(frozen=True, slots=True)
class PreparedScan:
    """Scan end points ready for ICP, in the base frame (m).

    ``points`` (m, 2) in scan order, smoothed along each surface (ICP's target polyline);
    ``sample`` (k, 2) every k-th raw point (ICP's source); ``normals`` (m, 2) of
    ``points``; ``corners`` (c, 3) as x, y, bisector angle; ``valid_ratio`` the share of
    beams with a return.
    """

    timestamp: float
    points: np.ndarray
    sample: np.ndarray
    normals: np.ndarray
    corners: np.ndarray | None
    valid_ratio: float

    def state_dict(self) -> dict[str, object]:
        return {
            "timestamp": self.timestamp,
            "points": self.points,
            "sample": self.sample,
            "normals": self.normals,
            "corners": self.corners,
            "valid_ratio": self.valid_ratio,
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, object]) -> PreparedScan:
        corners = state.get("corners")
        return cls(
            float(state["timestamp"]),
            np.array(state["points"], dtype=np.float64),
            np.array(state["sample"], dtype=np.float64),
            np.array(state["normals"], dtype=np.float64),
            None if corners is None else np.array(corners, dtype=np.float64),
            float(state["valid_ratio"]),
        )


@dataclass(frozen=True, slots=True)
class IcpResult:
    """ICP outcome: ``pose`` maps source points into the target frame.

    ``degenerate_direction`` is the unit vector (in the target frame) along which the scene does
    not constrain translation (a corridor), or None.
    """

    pose: np.ndarray
    inliers: int
    inlier_ratio: float
    rmse: float
    iterations: int
    converged: bool
    degenerate_direction: np.ndarray | None

    @property
    def ok(self) -> bool:
        """Enough matched points; ICP that hit its iteration limit still counts when it does."""
        return self.inliers > 0 and self.inlier_ratio >= MIN_INLIER_RATIO


def smooth_along_scan(points: np.ndarray, half_width: int, max_jump: float) -> np.ndarray:
    """Moving average of ``2 half_width + 1`` scan-order neighbours within one surface.

    Points whose window crosses a range jump (consecutive points over ``max_jump`` apart) or
    the scan ends are kept as they are. Averaging along the surface shrinks the range noise
    that makes the target polyline zig-zag, which would otherwise bias ICP.
    """
    n = points.shape[0]
    if half_width <= 0 or n < 2 * half_width + 1:
        return points
    gaps = np.hypot(*np.diff(points, axis=0).T) > max_jump
    breaks = np.concatenate(([0], np.cumsum(gaps)))  # surface id per point
    width = 2 * half_width + 1
    csum = np.vstack((np.zeros((1, 2)), np.cumsum(points, axis=0)))
    out = points.copy()
    centre = np.arange(half_width, n - half_width)
    same = breaks[centre - half_width] == breaks[centre + half_width]
    mean = (csum[centre + half_width + 1] - csum[centre - half_width]) / width
    out[centre[same]] = mean[same]
    return np.ascontiguousarray(out)


def stride_sample(points: np.ndarray, max_points: int) -> np.ndarray:
    """Every k-th point in scan order so that at most ``max_points`` remain (0 keeps all).

    A fixed stride, unlike picking one point per voxel, does not depend on the range noise,
    which would bias the registration (measured: 2.5e-4 rad per scan pair at 2 cm noise).
    """
    n = points.shape[0]
    if max_points <= 0 or n <= max_points:
        return points
    stride = -(-n // max_points)
    return np.ascontiguousarray(points[::stride])


def prepare_points(
    points: np.ndarray, timestamp: float, config: IcpConfig, valid_ratio: float = 1.0
) -> PreparedScan:
    """Prepare scan-ordered base-frame points (m, 2) for registration."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    surface = smooth_along_scan(points, SMOOTHING_HALF_WIDTH, MAX_JUMP)
    normals = K.scan_normals(surface, NORMAL_SPAN, MAX_JUMP)
    corners = None
    if config.feature_initial_guess:
        corners = K.scan_corners(
            points, CORNER_SPAN, MAX_JUMP, CORNER_MIN_ANGLE, CORNER_MAX_ANGLE, CORNER_STRAIGHTNESS
        )
    sample = stride_sample(points, config.source_points)
    return PreparedScan(timestamp, surface, sample, normals, corners, valid_ratio)


def prepare_scan(scan: LaserScan, mount: Pose2D, config: IcpConfig) -> PreparedScan:
    """Valid end points of ``scan`` mapped through the laser ``mount`` into the base frame."""
    mask = scan.valid_mask()
    local = stride_sample(scan.points(), config.target_points)
    base = transform_points(mount.as_array(), local) if local.shape[0] else local
    ratio = float(mask.mean()) if mask.size else 0.0
    return prepare_points(base, scan.timestamp, config, ratio)


def _params(config: IcpConfig) -> np.ndarray:
    return np.array(
        [
            config.max_iterations,
            config.max_correspondence_distance,
            config.final_correspondence_distance,
            config.translation_tolerance,
            config.rotation_tolerance,
            config.min_points,
            MAX_JUMP if config.match_surface else 0.0,
        ],
        dtype=np.float64,
    )


def _run(source: PreparedScan, target: PreparedScan, initial: np.ndarray, config: IcpConfig):
    return K.icp_point_to_point(
        source.sample,
        target.points,
        target.normals,
        config.grid_cell,
        np.ascontiguousarray(initial, dtype=np.float64),
        _params(config),
    )


def register(
    source: PreparedScan,
    target: PreparedScan,
    initial: np.ndarray | None = None,
    config: IcpConfig | None = None,
) -> IcpResult:
    """Align ``source`` onto ``target``; the result maps source points into the target frame.

    ``initial`` (3,) is the prior (x, y, theta), identity when None. When both scans carry
    corners, the best corner-correspondence hypotheses are tried as further starting points and
    the result with the most inliers (then the lowest RMSE) wins.
    """
    config = config or IcpConfig()
    if source.sample.shape[0] < config.min_points or target.points.shape[0] < config.min_points:
        return IcpResult(
            np.zeros(3) if initial is None else np.asarray(initial, float),
            0,
            0.0,
            math.inf,
            0,
            False,
            None,
        )
    starts = [np.zeros(3) if initial is None else np.asarray(initial, dtype=np.float64)]
    if source.corners is not None and target.corners is not None:
        if source.corners.shape[0] and target.corners.shape[0]:
            hyps = K.corner_hypotheses(
                source.corners,
                target.corners,
                CORNER_POSITION_TOLERANCE,
                CORNER_ANGLE_TOLERANCE,
                CORNER_HYPOTHESES,
            )
            starts.extend(np.array([h[0], h[1], h[2]]) for h in hyps if h[3] >= 2)
    best = None
    for start in starts:
        pose, info = _run(source, target, start, config)
        key = (info[0], -info[1])
        if best is None or key > best[0]:
            best = (key, pose, info)
    _, pose, info = best
    return IcpResult(
        pose=pose,
        inliers=int(info[0]),
        inlier_ratio=float(info[7]),
        rmse=float(info[1]),
        iterations=int(info[2]),
        converged=bool(info[3] > 0.0),
        degenerate_direction=_degenerate_direction(info[4], info[5], info[6]),
    )


def _degenerate_direction(a00: float, a01: float, a11: float) -> np.ndarray | None:
    """Eigenvector of the smallest eigenvalue of the normal matrix when it is near zero."""
    trace = a00 + a11
    if trace <= 0.0:
        return None
    half_gap = math.sqrt(max(0.25 * (a00 - a11) ** 2 + a01 * a01, 0.0))
    small, large = 0.5 * trace - half_gap, 0.5 * trace + half_gap
    if small > DEGENERACY_RATIO * large:
        return None
    # Eigenvector of `small`: (a01, small - a00) or (small - a11, a01).
    v = (
        np.array([a01, small - a00])
        if abs(a01) > 1e-12
        else (np.array([1.0, 0.0]) if a00 <= a11 else np.array([0.0, 1.0]))
    )
    return v / np.linalg.norm(v)
