"""SE(2) helpers on arrays of poses ``[..., 3] = (x, y, theta)``; metres and radians."""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_angles", "compose", "inverse", "between", "interpolate", "transform_points"]


def wrap_angles(angles: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to [-pi, pi)."""
    return (np.asarray(angles) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return ``a (+) b`` for poses of shape (..., 3): ``b`` is expressed in ``a``'s frame."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast(a, b).shape, dtype=np.float64)
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap_angles(a[..., 2] + b[..., 2])
    return out


def inverse(a: np.ndarray) -> np.ndarray:
    """Return the inverse pose ``a^-1`` for poses of shape (..., 3)."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty_like(a)
    out[..., 0] = -c * a[..., 0] - s * a[..., 1]
    out[..., 1] = s * a[..., 0] - c * a[..., 1]
    out[..., 2] = wrap_angles(-a[..., 2])
    return out


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the relative motion ``a^-1 (+) b`` (``b`` seen from ``a``)."""
    return compose(inverse(a), b)


def interpolate(a: np.ndarray, b: np.ndarray, fraction: float | np.ndarray) -> np.ndarray:
    """Interpolate between poses ``a`` and ``b`` at ``fraction`` in [0, 1].

    Translation is linear and heading follows the shortest arc, which matches SE(2) geodesic
    interpolation closely for the small inter-message motions of wheel odometry.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    f = np.asarray(fraction, dtype=np.float64)
    out = np.empty(np.broadcast(a, b).shape, dtype=np.float64)
    out[..., :2] = a[..., :2] + (b[..., :2] - a[..., :2]) * f[..., None]
    out[..., 2] = wrap_angles(a[..., 2] + wrap_angles(b[..., 2] - a[..., 2]) * f)
    return out


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points of shape (m, 2) from the frame of ``pose`` (3,) to its parent frame."""
    pose = np.asarray(pose, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    out = np.empty_like(points)
    out[:, 0] = pose[0] + c * points[:, 0] - s * points[:, 1]
    out[:, 1] = pose[1] + s * points[:, 0] + c * points[:, 1]
    return out
