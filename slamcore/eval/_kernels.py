"""Numba kernels of the evaluation package: an exact Euclidean distance transform.

Felzenszwalb and Huttenlocher (2012), "Distance transforms of sampled functions": the squared
Euclidean distance transform separates into 1-D lower envelopes of parabolas, one pass over the
columns and one over the rows, O(H W).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _lower_envelope_1d(f, out, v, z):  # pragma: no cover - compiled
    """1-D squared distance transform of sampled function ``f`` (inf = no feature) into ``out``.

    ``v`` (int64, n) and ``z`` (float64, n + 1) are scratch buffers.
    """
    n = f.shape[0]
    k = -1
    for q in range(n):
        fq = f[q]
        if not np.isfinite(fq):
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -np.inf
            z[1] = np.inf
            continue
        p = v[k]
        s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        while s <= z[k]:
            k -= 1
            p = v[k]
            s = ((fq + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        for i in range(n):
            out[i] = np.inf
        return
    j = 0
    for i in range(n):
        while z[j + 1] < i:
            j += 1
        d = i - v[j]
        out[i] = d * d + f[v[j]]


@njit(cache=True, nogil=True)
def squared_distance_transform(mask):  # pragma: no cover - compiled
    """Squared Euclidean distance (in cells^2) from every cell to the nearest True cell of ``mask``.

    ``mask`` is a C-contiguous bool array (H, W); the result is float64 (H, W), inf everywhere
    when ``mask`` has no True cell.
    """
    height, width = mask.shape
    size = max(height, width)
    v = np.empty(size, dtype=np.int64)
    z = np.empty(size + 1, dtype=np.float64)
    column = np.empty(height, dtype=np.float64)
    column_out = np.empty(height, dtype=np.float64)
    partial = np.empty((height, width), dtype=np.float64)
    for c in range(width):
        for r in range(height):
            column[r] = 0.0 if mask[r, c] else np.inf
        _lower_envelope_1d(column, column_out, v, z)
        for r in range(height):
            partial[r, c] = column_out[r]
    out = np.empty((height, width), dtype=np.float64)
    for r in range(height):
        _lower_envelope_1d(partial[r], out[r], v, z)
    return out
