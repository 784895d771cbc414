"""Numba kernels of the simulator: exact grid ray casting, distance transform, geodesic BFS.

All kernels take contiguous arrays; grids are indexed ``[row, col]`` with row 0 at the lowest y.

Notes
-----
Ray casting is the voxel traversal of Amanatides & Woo (1987), "A fast voxel traversal algorithm
for ray tracing": it visits every cell a ray crosses, in order, and the range is the exact
distance to the boundary of the first occupied cell, not a sampled approximation.
The distance transform is the exact squared Euclidean transform of Felzenszwalb & Huttenlocher
(2012), "Distance transforms of sampled functions", applied to columns then rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_BIG = 1.0e20


@njit(cache=True, nogil=True)
def _cast_one(occupied, origin_x, origin_y, resolution, x0, y0, angle, range_max):
    """Distance (m) from ``(x0, y0)`` along ``angle`` to the first occupied cell, or inf."""
    height, width = occupied.shape
    # Work in cell units: the grid spans [0, width) x [0, height).
    px = (x0 - origin_x) / resolution
    py = (y0 - origin_y) / resolution
    dx = math.cos(angle)
    dy = math.sin(angle)
    t_max_cells = range_max / resolution
    # Clip the ray to the grid's bounding box (slab method); outside the grid is free space.
    t_enter = 0.0
    t_exit = t_max_cells
    if dx != 0.0:
        ta = (0.0 - px) / dx
        tb = (width - px) / dx
        if ta > tb:
            ta, tb = tb, ta
        t_enter = max(t_enter, ta)
        t_exit = min(t_exit, tb)
    elif px < 0.0 or px >= width:
        return math.inf
    if dy != 0.0:
        ta = (0.0 - py) / dy
        tb = (height - py) / dy
        if ta > tb:
            ta, tb = tb, ta
        t_enter = max(t_enter, ta)
        t_exit = min(t_exit, tb)
    elif py < 0.0 or py >= height:
        return math.inf
    if t_enter >= t_exit:
        return math.inf
    sx = px + t_enter * dx
    sy = py + t_enter * dy
    col = min(max(int(math.floor(sx)), 0), width - 1)
    row = min(max(int(math.floor(sy)), 0), height - 1)
    if dx > 0.0:
        step_col = 1
        t_next_x = t_enter + (col + 1.0 - sx) / dx
        t_delta_x = 1.0 / dx
    elif dx < 0.0:
        step_col = -1
        t_next_x = t_enter + (col - sx) / dx
        t_delta_x = -1.0 / dx
    else:
        step_col = 0
        t_next_x = _BIG
        t_delta_x = _BIG
    if dy > 0.0:
        step_row = 1
        t_next_y = t_enter + (row + 1.0 - sy) / dy
        t_delta_y = 1.0 / dy
    elif dy < 0.0:
        step_row = -1
        t_next_y = t_enter + (row - sy) / dy
        t_delta_y = -1.0 / dy
    else:
        step_row = 0
        t_next_y = _BIG
        t_delta_y = _BIG
    t = t_enter
    while t <= t_exit:
        if occupied[row, col]:
            return t * resolution
        if t_next_x < t_next_y:
            t = t_next_x
            t_next_x += t_delta_x
            col += step_col
            if col < 0 or col >= width:
                return math.inf
        else:
            t = t_next_y
            t_next_y += t_delta_y
            row += step_row
            if row < 0 or row >= height:
                return math.inf
    return math.inf


@njit(cache=True, nogil=True)
def cast_rays(occupied, origin_x, origin_y, resolution, xs, ys, angles, range_max, out):
    """Cast ``n`` rays into a boolean grid; write each range (m) to ``out``.

    Parameters
    ----------
    occupied : bool (H, W), True where a cell blocks the beam; row 0 is the lowest y.
    origin_x, origin_y : world position (m) of the lower-left corner of cell (0, 0).
    resolution : cell side (m).
    xs, ys, angles : float64 (n,), ray origins (m) and directions (rad) in the world frame.
    range_max : rays that hit nothing within this distance (m) give ``inf``.
    out : float64 (n,), written in place. A ray starting inside an occupied cell gives 0.
    """
    for i in range(angles.shape[0]):
        r = _cast_one(occupied, origin_x, origin_y, resolution, xs[i], ys[i], angles[i], range_max)
        out[i] = r if r <= range_max else math.inf


@njit(cache=True, nogil=True)
def _clip_to_grid(px, py, dx, dy, width, height, t_max):
    """Entry and exit ray parameters (cells) of the grid box, or (1, 0) when it misses."""
    t_enter = 0.0
    t_exit = t_max
    if dx != 0.0:
        ta = (0.0 - px) / dx
        tb = (width - px) / dx
        if ta > tb:
            ta, tb = tb, ta
        t_enter = max(t_enter, ta)
        t_exit = min(t_exit, tb)
    elif px < 0.0 or px >= width:
        return 1.0, 0.0
    if dy != 0.0:
        ta = (0.0 - py) / dy
        tb = (height - py) / dy
        if ta > tb:
            ta, tb = tb, ta
        t_enter = max(t_enter, ta)
        t_exit = min(t_exit, tb)
    elif py < 0.0 or py >= height:
        return 1.0, 0.0
    return t_enter, t_exit


#: Cells the skipping caster walks cell by cell before it looks at the clearance again.
_WALK_CELLS = 4


@njit(cache=True, nogil=True)
def _cast_one_skipping(occupied, clearance, px, py, dx, dy, t_max):
    """Range (cells) along a ray in cell units, jumping through open space; inf if no hit.

    Where the clearance ``D`` (cells, centre of this cell to the nearest occupied centre) is
    large, every point within ``D - sqrt(2)`` of this cell's centre is outside all occupied
    cells, so the ray may jump ``D - 1.5`` cells; near walls it walks cell by cell (exact).
    """
    height, width = occupied.shape
    t, t_exit = _clip_to_grid(px, py, dx, dy, width, height, t_max)
    if t >= t_exit:
        return math.inf
    while t <= t_exit:
        x = px + t * dx
        y = py + t * dy
        col = min(max(int(math.floor(x)), 0), width - 1)
        row = min(max(int(math.floor(y)), 0), height - 1)
        jump = clearance[row, col] - 1.5
        if jump > 0.5:
            t += jump
            continue
        # Walk a few cells exactly (Amanatides & Woo) from the point at t.
        if dx > 0.0:
            step_col, t_next_x, t_delta_x = 1, t + (col + 1.0 - x) / dx, 1.0 / dx
        elif dx < 0.0:
            step_col, t_next_x, t_delta_x = -1, t + (col - x) / dx, -1.0 / dx
        else:
            step_col, t_next_x, t_delta_x = 0, _BIG, _BIG
        if dy > 0.0:
            step_row, t_next_y, t_delta_y = 1, t + (row + 1.0 - y) / dy, 1.0 / dy
        elif dy < 0.0:
            step_row, t_next_y, t_delta_y = -1, t + (row - y) / dy, -1.0 / dy
        else:
            step_row, t_next_y, t_delta_y = 0, _BIG, _BIG
        for _ in range(_WALK_CELLS):
            if t > t_exit:
                return math.inf
            if occupied[row, col]:
                return t
            if t_next_x < t_next_y:
                t = t_next_x
                t_next_x += t_delta_x
                col += step_col
                if col < 0 or col >= width:
                    return math.inf
            else:
                t = t_next_y
                t_next_y += t_delta_y
                row += step_row
                if row < 0 or row >= height:
                    return math.inf
    return math.inf


@njit(cache=True, nogil=True)
def cast_rays_skipping(
    occupied, clearance, origin_x, origin_y, resolution, xs, ys, angles, range_max, out
):
    """:func:`cast_rays` with empty-space skipping; the same ranges, several times faster.

    ``clearance`` is float32 (H, W): Euclidean distance in cells from each cell centre to the
    nearest occupied cell centre (``sqrt`` of :func:`squared_distance_transform`).
    """
    t_max = range_max / resolution
    for i in range(angles.shape[0]):
        px = (xs[i] - origin_x) / resolution
        py = (ys[i] - origin_y) / resolution
        t = _cast_one_skipping(
            occupied, clearance, px, py, math.cos(angles[i]), math.sin(angles[i]), t_max
        )
        r = t * resolution
        out[i] = r if r <= range_max else math.inf


@njit(cache=True, nogil=True)
def noisy_readings(
    true_ranges, normals, uniforms, noise_std, noise_fraction, dropout, range_min, range_max, out
):
    """LiDAR readings from exact ranges (all arrays (n,); ``out`` float32, written in place).

    A hit ``r`` reads ``r + (noise_std + noise_fraction * r) * normal``; it is NaN when its
    uniform draw is below ``dropout`` or the reading is below ``range_min``, and inf at or
    beyond ``range_max``. No hit (inf) stays inf.
    """
    for i in range(true_ranges.shape[0]):
        r = true_ranges[i]
        if not math.isfinite(r):
            out[i] = math.inf
            continue
        reading = r + (noise_std + noise_fraction * r) * normals[i]
        if uniforms[i] < dropout or reading < range_min:
            out[i] = math.nan
        elif reading >= range_max:
            out[i] = math.inf
        else:
            out[i] = reading


@njit(cache=True, nogil=True)
def _edt_1d(f, out, v, z):
    """Lower envelope of parabolas (Felzenszwalb & Huttenlocher 2012, algorithm 1)."""
    n = f.shape[0]
    k = 0
    v[0] = 0
    z[0] = -_BIG
    z[1] = _BIG
    for q in range(1, n):
        s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        while s <= z[k]:
            k -= 1
            s = ((f[q] + q * q) - (f[v[k]] + v[k] * v[k])) / (2.0 * q - 2.0 * v[k])
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = _BIG
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        out[q] = (q - v[k]) * (q - v[k]) + f[v[k]]


@njit(cache=True, nogil=True)
def squared_distance_transform(occupied):
    """Squared Euclidean distance (in cells^2) from every cell centre to the nearest occupied one.

    ``occupied`` is bool (H, W). A grid without occupied cells gives ~1e20 everywhere.
    Returns float64 (H, W).
    """
    height, width = occupied.shape
    n = max(height, width)
    f = np.empty(n, dtype=np.float64)
    line = np.empty(n, dtype=np.float64)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1, dtype=np.float64)
    out = np.empty((height, width), dtype=np.float64)
    for c in range(width):
        for r in range(height):
            f[r] = 0.0 if occupied[r, c] else _BIG
        _edt_1d(f[:height], line[:height], v, z)
        for r in range(height):
            out[r, c] = line[r]
    for r in range(height):
        for c in range(width):
            f[c] = out[r, c]
        _edt_1d(f[:width], line[:width], v, z)
        for c in range(width):
            out[r, c] = min(line[c], _BIG)
    return out


@njit(cache=True, nogil=True)
def descend(field, row, col):
    """Follow ``field`` (e.g. a geodesic distance) downhill over 8 neighbours to a zero.

    Returns int64 (k, 2) ``(row, col)`` cells from the start to the first cell with value 0,
    or up to where no neighbour is lower (then the last cell is not a zero).
    """
    height, width = field.shape
    path = np.empty((height * width, 2), dtype=np.int64)
    n = 0
    r, c = row, col
    while True:
        path[n, 0] = r
        path[n, 1] = c
        n += 1
        best = field[r, c]
        if best <= 0.0 or n >= height * width:
            break
        best_r, best_c = r, c
        for dr in range(-1, 2):
            for dc in range(-1, 2):
                rr, cc = r + dr, c + dc
                if 0 <= rr < height and 0 <= cc < width and field[rr, cc] < best:
                    best = field[rr, cc]
                    best_r, best_c = rr, cc
        if best_r == r and best_c == c:
            break
        r, c = best_r, best_c
    return path[:n].copy()


@njit(cache=True, nogil=True)
def flood_fill(passable, start_rows, start_cols):
    """bool (H, W): cells reachable over 4-connected ``passable`` cells from the start cells.

    4-connectivity, so a diagonal line of wall cells is never crossed.
    """
    height, width = passable.shape
    reached = np.zeros((height, width), dtype=np.bool_)
    stack = np.empty(height * width + start_rows.shape[0], dtype=np.int64)
    size = 0
    for s in range(start_rows.shape[0]):
        r, c = start_rows[s], start_cols[s]
        if passable[r, c] and not reached[r, c]:
            reached[r, c] = True
            stack[size] = r * width + c
            size += 1
    while size > 0:
        size -= 1
        index = stack[size]
        r = index // width
        c = index - r * width
        for k in range(4):
            rr = r + (1 if k == 0 else -1 if k == 1 else 0)
            cc = c + (1 if k == 2 else -1 if k == 3 else 0)
            if 0 <= rr < height and 0 <= cc < width and passable[rr, cc] and not reached[rr, cc]:
                reached[rr, cc] = True
                stack[size] = rr * width + cc
                size += 1
    return reached


@njit(cache=True, nogil=True)
def occlude_with_discs(xs, ys, angles, centres, radii, ranges):
    """Shorten ``ranges`` (m, in place) where a beam meets a disc before its current range.

    Beams start at ``(xs, ys)`` (m) along ``angles`` (rad); discs have ``centres`` (P, 2) and
    ``radii`` (P,). A beam that starts inside a disc ignores that disc.
    """
    for i in range(angles.shape[0]):
        dx = math.cos(angles[i])
        dy = math.sin(angles[i])
        for k in range(centres.shape[0]):
            ox = xs[i] - centres[k, 0]
            oy = ys[i] - centres[k, 1]
            c = ox * ox + oy * oy - radii[k] * radii[k]
            if c <= 0.0:
                continue
            b = ox * dx + oy * dy
            disc = b * b - c
            if b >= 0.0 or disc < 0.0:
                continue
            t = -b - math.sqrt(disc)
            if t < ranges[i]:
                ranges[i] = t
