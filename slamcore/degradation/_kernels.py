"""Numba kernels of the degradation detectors (one call per filter update, microseconds).

- :func:`hessian_degrees`: degree ``1 - sqrt(lambda_min / lambda_max)`` and weak axis of the
  translational 2x2 block of each particle's scan-match Hessian (closed-form eigen-solution).
- :func:`normalize_cloud_corrected` / :func:`normalize_cloud_faithful`: the MLP's 60 inputs
  (see :mod:`slamcore.degradation.mlp` for the two normalizations).
- :func:`mlp_forward`: the 60-20-14-4-2 ReLU network and its softmax, for one input vector.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def hessian_degrees(hessians, out_degrees, out_axes):
    """Fill ``out_degrees`` (N,) and ``out_axes`` (N, 2) from ``hessians`` (N, 3, 3)."""
    for i in range(hessians.shape[0]):
        a = hessians[i, 0, 0]
        d = hessians[i, 1, 1]
        b = 0.5 * (hessians[i, 0, 1] + hessians[i, 1, 0])
        if not (np.isfinite(a) and np.isfinite(b) and np.isfinite(d)):
            out_degrees[i] = 1.0
            out_axes[i, 0] = 1.0
            out_axes[i, 1] = 0.0
            continue
        mean = 0.5 * (a + d)
        radius = np.hypot(0.5 * (a - d), b)
        smallest = mean - radius
        largest = mean + radius
        if largest > 0.0:
            out_degrees[i] = 1.0 - np.sqrt(max(smallest, 0.0) / largest)
        else:
            out_degrees[i] = 1.0
        if abs(b) > 1e-300:
            x, y = b, smallest - a
        elif a <= d:
            x, y = 1.0, 0.0
        else:
            x, y = 0.0, 1.0
        norm = np.hypot(x, y)
        out_axes[i, 0] = x / norm
        out_axes[i, 1] = y / norm


@njit(cache=True, nogil=True)
def normalize_cloud_faithful(xy, out):
    """Per-axis z-score of ``xy`` (n, 2) into ``out`` (2 n,), row-major (x0, y0, x1, ...)."""
    n = xy.shape[0]
    for axis in range(2):
        mean = 0.0
        for k in range(n):
            mean += xy[k, axis]
        mean /= n
        var = 0.0
        for k in range(n):
            var += (xy[k, axis] - mean) ** 2
        std = np.sqrt(var / n)
        if std < 1e-12:
            std = 1.0
        for k in range(n):
            out[2 * k + axis] = (xy[k, axis] - mean) / std


@njit(cache=True, nogil=True)
def normalize_cloud_corrected(xy, scale, limit, out):
    """Centre, rotate into principal axes (major first), sort by the major axis, divide by
    ``scale`` (m) and clip to ``+-limit``; ``out`` (2 n,) row-major."""
    n = xy.shape[0]
    mx = 0.0
    my = 0.0
    for k in range(n):
        mx += xy[k, 0]
        my += xy[k, 1]
    mx /= n
    my /= n
    axis = np.empty(2)
    cloud_major_axis(xy, axis)
    ux, uy = axis[0], axis[1]
    if ux < 0.0 or (ux == 0.0 and uy < 0.0):  # fix the sign: numpy's eigh is not unique either
        ux, uy = -ux, -uy
    major = np.empty(n)
    minor = np.empty(n)
    for k in range(n):
        dx = xy[k, 0] - mx
        dy = xy[k, 1] - my
        major[k] = dx * ux + dy * uy
        minor[k] = -dx * uy + dy * ux
    order = np.argsort(major, kind="mergesort")
    for k in range(n):
        j = order[k]
        out[2 * k] = min(max(major[j] / scale, -limit), limit)
        out[2 * k + 1] = min(max(minor[j] / scale, -limit), limit)


@njit(cache=True, nogil=True)
def _dense(x, w, b, relu):
    out = b.copy()
    for i in range(w.shape[0]):
        xi = x[i]
        if xi != 0.0:
            for j in range(w.shape[1]):
                out[j] += xi * w[i, j]
    if relu:
        for j in range(out.shape[0]):
            if out[j] < 0.0:
                out[j] = 0.0
    return out


@njit(cache=True, nogil=True)
def mlp_forward(x, w0, b0, w1, b1, w2, b2, w3, b3):
    """Softmax (2,) of the four-layer ReLU network for one input ``x`` (60,)."""
    h = _dense(x, w0, b0, True)
    h = _dense(h, w1, b1, True)
    h = _dense(h, w2, b2, True)
    logits = _dense(h, w3, b3, False)
    peak = max(logits[0], logits[1])
    e0 = np.exp(logits[0] - peak)
    e1 = np.exp(logits[1] - peak)
    out = np.empty(2)
    out[0] = e0 / (e0 + e1)
    out[1] = e1 / (e0 + e1)
    return out


@njit(cache=True, nogil=True)
def logistic_confidence(raw, threshold, softness, out):
    """``out = 1 / (1 + exp(-(raw - threshold) / softness))``, elementwise, clipped at +-50."""
    for i in range(raw.shape[0]):
        z = (raw[i] - threshold) / softness
        z = min(max(z, -50.0), 50.0)
        out[i] = 1.0 / (1.0 + np.exp(-z))


@njit(cache=True, nogil=True)
def cloud_major_axis(xy, out):
    """Unit vector ``out`` (2,) of the largest spread of the points ``xy`` (n, 2)."""
    n = xy.shape[0]
    mx = 0.0
    my = 0.0
    for k in range(n):
        mx += xy[k, 0]
        my += xy[k, 1]
    mx /= max(n, 1)
    my /= max(n, 1)
    sxx = 0.0
    sxy = 0.0
    syy = 0.0
    for k in range(n):
        dx = xy[k, 0] - mx
        dy = xy[k, 1] - my
        sxx += dx * dx
        sxy += dx * dy
        syy += dy * dy
    largest = 0.5 * (sxx + syy) + np.hypot(0.5 * (sxx - syy), sxy)
    if abs(sxy) > 1e-300:
        ux, uy = sxy, largest - sxx
    elif sxx >= syy:
        ux, uy = 1.0, 0.0
    else:
        ux, uy = 0.0, 1.0
    norm = np.hypot(ux, uy)
    out[0] = ux / norm
    out[1] = uy / norm
