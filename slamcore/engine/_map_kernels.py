"""Numba kernels of the copy-on-write tiled particle maps (see :mod:`slamcore.engine.tilemap`).

Layout shared by every kernel:

- ``pool``: float32 (capacity, T, T) log-odds tiles, ``pool[slot, row, col]``, row = +y.
- ``refcount``: int32 (capacity,) number of table entries that point at each slot.
- ``free_stack`` / ``free_top``: int32 stack of free slots; ``free_top[0]`` is its height.
- ``tables``: int32 (N, nty, ntx) per-particle tile tables, slot index or -1 (unknown tile).
- ``stamps``: int64 (N, nty, ntx) map version at which each particle's tile was last written.
- ``pyramid``: float32 (capacity, PYRAMID_SIZE(T)) per slot, the max-pyramid of the tile's
  positive log-odds: level k (1..3) holds ``max(0, max log-odds)`` of blocks of 2^k x 2^k
  cells, row-major, level k starting at ``pyramid_offset(T, k)``. The matcher reads its coarse
  levels in one lookup; it is kept exact on every write (cheap: only writes that touch a
  positive value change it).
- Cells are world aligned: world cell ``(ix, iy) = floor((x, y) / resolution)``; table entry
  ``(ty, tx)`` holds world cells ``ix in [(tx + otx) T, (tx + otx + 1) T)``, likewise for y.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# What a beam contributes (see ``beam_end_cells``).
BEAM_SKIP = 0  # NaN, -inf or below range_min: no information, never an obstacle
BEAM_HIT = 1  # a real return: free cells up to the end cell, the end cell occupied
BEAM_CLEAR = 2  # no return (+inf or >= range_max): free cells up to max_clear_range
PYRAMID_LEVELS = 3  # blocks of 2, 4 and 8 cells


@njit(cache=True, nogil=True)
def pyramid_offset(tile_size, level):
    """Start of pyramid ``level`` (1..PYRAMID_LEVELS) in a slot's flat pyramid row."""
    offset = 0
    for k in range(1, level):
        side = tile_size >> k
        offset += side * side
    return offset


@njit(cache=True, nogil=True)
def _raise_pyramid(pyramid, slot, tile_size, lx, ly, value):
    """A cell of the tile rose to ``value`` > 0: lift every pyramid block that holds it."""
    for k in range(1, PYRAMID_LEVELS + 1):
        side = tile_size >> k
        index = pyramid_offset(tile_size, k) + (ly >> k) * side + (lx >> k)
        if pyramid[slot, index] >= value:
            return
        pyramid[slot, index] = value


@njit(cache=True, nogil=True)
def _lower_pyramid(pool, pyramid, slot, tile_size, lx, ly):
    """A positive cell of the tile decreased: recompute the blocks that hold it from below."""
    for k in range(1, PYRAMID_LEVELS + 1):
        side = tile_size >> k
        bx = lx >> k
        by = ly >> k
        best = 0.0
        if k == 1:
            for j in range(2):
                for i in range(2):
                    best = max(best, pool[slot, 2 * by + j, 2 * bx + i])
        else:
            below = pyramid_offset(tile_size, k - 1)
            below_side = tile_size >> (k - 1)
            for j in range(2):
                for i in range(2):
                    best = max(best, pyramid[slot, below + (2 * by + j) * below_side + 2 * bx + i])
        pyramid[slot, pyramid_offset(tile_size, k) + by * side + bx] = best


@njit(cache=True, nogil=True)
def rebuild_pyramid(pool, pyramid, slot, tile_size):
    """Recompute one slot's whole pyramid from its cells (checkpoint load, tests)."""
    pyramid[slot, :] = 0.0
    for ly in range(tile_size):
        for lx in range(tile_size):
            value = pool[slot, ly, lx]
            if value > 0.0:
                _raise_pyramid(pyramid, slot, tile_size, lx, ly, value)


@njit(cache=True, nogil=True)
def rebuild_pyramids(pool, pyramid, refcount):
    """Recompute the pyramid of every slot in use."""
    for slot in range(pool.shape[0]):
        if refcount[slot] > 0:
            rebuild_pyramid(pool, pyramid, slot, pool.shape[1])


@njit(cache=True, nogil=True)
def _write_cell(pool, pyramid, slot, tile_size, lx, ly, delta, l_min, l_max):
    """Add ``delta`` to a cell, clamp to [l_min, l_max], keep the pyramid exact."""
    old = pool[slot, ly, lx]
    value = old + delta
    if value < l_min:
        value = l_min
    elif value > l_max:
        value = l_max
    pool[slot, ly, lx] = value
    if value > old:
        if value > 0.0:
            _raise_pyramid(pyramid, slot, tile_size, lx, ly, value)
    elif value < old and old > 0.0:
        _lower_pyramid(pool, pyramid, slot, tile_size, lx, ly)


@njit(cache=True, nogil=True)
def beam_end_cells(
    sensor_poses, ranges, angles, range_min, range_max, max_clear_range, usable_range,
    resolution, particles,
):  # fmt: skip
    """World end cell and kind of every beam of every listed particle.

    A real return farther than ``usable_range`` (m, <= 0: no limit) marks no obstacle and only
    clears up to ``usable_range`` (GMapping's ``maxUrange``).

    Returns ``start`` int64 (P, 2) sensor cells, ``end`` int64 (P, n, 2) end cells and ``kind``
    int8 (n,) per beam (``BEAM_SKIP``, ``BEAM_HIT``, ``BEAM_CLEAR``).
    """
    n_beams = ranges.shape[0]
    n_sel = particles.shape[0]
    kind = np.zeros(n_beams, dtype=np.int8)
    length = np.zeros(n_beams, dtype=np.float64)
    for b in range(n_beams):
        r = ranges[b]
        if math.isnan(r) or r < range_min:
            kind[b] = BEAM_SKIP
        elif r >= range_max or math.isinf(r):
            if max_clear_range > 0.0:
                kind[b] = BEAM_CLEAR
                length[b] = min(max_clear_range, range_max)
        elif usable_range > 0.0 and r > usable_range:
            kind[b] = BEAM_CLEAR
            length[b] = usable_range
        else:
            kind[b] = BEAM_HIT
            length[b] = r
    start = np.empty((n_sel, 2), dtype=np.int64)
    end = np.empty((n_sel, n_beams, 2), dtype=np.int64)
    inv_res = 1.0 / resolution
    for k in range(n_sel):
        p = particles[k]
        x, y, th = sensor_poses[p, 0], sensor_poses[p, 1], sensor_poses[p, 2]
        sx = int(math.floor(x * inv_res))
        sy = int(math.floor(y * inv_res))
        start[k, 0] = sx
        start[k, 1] = sy
        for b in range(n_beams):
            if kind[b] == BEAM_SKIP:
                end[k, b, 0] = sx
                end[k, b, 1] = sy
                continue
            a = th + angles[b]
            end[k, b, 0] = int(math.floor((x + length[b] * math.cos(a)) * inv_res))
            end[k, b, 1] = int(math.floor((y + length[b] * math.sin(a)) * inv_res))
    return start, end, kind


@njit(cache=True, nogil=True)
def _changes(old, delta, l_min, l_max):
    """Whether adding ``delta`` to log-odds ``old`` (float32) and clamping changes the value."""
    value = old + delta
    if value < l_min:
        value = l_min
    elif value > l_max:
        value = l_max
    return np.float32(value) != old


@njit(cache=True, nogil=True)
def _writable_slot(pool, pyramid, refcount, free_stack, free_top, tables, p, ty, tx):
    """Slot of particle ``p``'s tile (ty, tx) that only ``p`` references; -1 if the pool is full.

    An unknown tile gets a fresh zeroed slot; a shared tile (refcount > 1) is copied first.
    """
    slot = tables[p, ty, tx]
    if slot >= 0 and refcount[slot] == 1:
        return slot
    top = free_top[0]
    if top == 0:
        return -1
    fresh = free_stack[top - 1]
    free_top[0] = top - 1
    if slot < 0:
        pool[fresh, :, :] = 0.0
        pyramid[fresh, :] = 0.0
    else:
        pool[fresh, :, :] = pool[slot, :, :]
        pyramid[fresh, :] = pyramid[slot, :]
        refcount[slot] -= 1
    refcount[fresh] = 1
    tables[p, ty, tx] = fresh
    return fresh


@njit(cache=True, nogil=True)
def _particle_tile_bound(start, end, k, kind, tile_size, base_x, base_y):
    """Upper bound on the tiles one particle's scan touches (its tile bounding box)."""
    x0 = start[k, 0]
    x1 = start[k, 0]
    y0 = start[k, 1]
    y1 = start[k, 1]
    for b in range(end.shape[1]):
        if kind[b] == BEAM_SKIP:
            continue
        x0 = min(x0, end[k, b, 0])
        x1 = max(x1, end[k, b, 0])
        y0 = min(y0, end[k, b, 1])
        y1 = max(y1, end[k, b, 1])
    ntx = (x1 - base_x) // tile_size - (x0 - base_x) // tile_size + 1
    nty = (y1 - base_y) // tile_size - (y0 - base_y) // tile_size + 1
    return ntx * nty


@njit(cache=True, nogil=True)
def insert_rays(
    pool, pyramid, refcount, free_stack, free_top, tables, stamps, version, base_x, base_y,
    tile_size, start, end, kind, particles, first, l_occ, l_free, l_min, l_max, free_cells,
):  # fmt: skip
    """Ray-cast one scan into the maps of ``particles[first:]``, copy-on-write.

    Cells on each beam's Bresenham line from the sensor cell up to (not including) the end cell
    get ``l_free``; the end cell of a hit gets ``l_occ``, of a no-return beam ``l_free``; values
    are clamped to [l_min, l_max] after every addition. ``base_x``/``base_y`` are the world
    cell of table cell (0, 0); the tables must already cover every cell of the scan. Before
    each particle the pool must hold enough free slots for its tile bounding box; if not, the
    kernel stops and returns ``(position in particles, slots needed)`` so that the caller grows
    the pool and calls again with ``first`` = that position: every particle is processed
    exactly once. Returns ``(len(particles), 0)`` when done.

    ``free_cells`` > 0 limits the free space a beam clears to that many cells (Euclidean) from
    the sensor: farther cells on the line are left as they are, so a long beam marks its end
    point without allocating every tile on its way. 0 clears the whole line.
    """
    free_sq = free_cells * free_cells
    for k in range(first, particles.shape[0]):
        need = _particle_tile_bound(start, end, k, kind, tile_size, base_x, base_y)
        if free_top[0] < need:
            return k, need
        p = particles[k]
        x0 = start[k, 0] - base_x
        y0 = start[k, 1] - base_y
        tx0 = x0 // tile_size
        ty0 = y0 // tile_size
        for b in range(kind.shape[0]):
            if kind[b] == BEAM_SKIP:
                continue
            x1 = end[k, b, 0] - base_x
            y1 = end[k, b, 1] - base_y
            # Bresenham over all octants, tracking the tile and the cell inside it.
            dx = abs(x1 - x0)
            dy = -abs(y1 - y0)
            step_x = 1 if x0 < x1 else -1
            step_y = 1 if y0 < y1 else -1
            err = dx + dy
            cx = x0
            cy = y0
            tx = tx0
            ty = ty0
            lx = x0 - tx * tile_size
            ly = y0 - ty * tile_size
            # A tile is copied (or allocated) only when a cell in it really changes: cells
            # already clamped at l_min or l_max stay as they are, so well-observed regions stay
            # shared between particles.
            slot = tables[p, ty, tx]
            owned = slot >= 0 and refcount[slot] == 1
            while cx != x1 or cy != y1:
                old = pool[slot, ly, lx] if slot >= 0 else np.float32(0.0)
                near = free_sq <= 0 or (cx - x0) ** 2 + (cy - y0) ** 2 <= free_sq
                if near and _changes(old, l_free, l_min, l_max):
                    if not owned:
                        slot = _writable_slot(
                            pool, pyramid, refcount, free_stack, free_top, tables, p, ty, tx
                        )
                        owned = True
                    stamps[p, ty, tx] = version
                    if old <= 0.0:  # fast path: free space stays free, the pyramid is unaffected
                        pool[slot, ly, lx] = max(old + l_free, l_min)
                    else:
                        _write_cell(pool, pyramid, slot, tile_size, lx, ly, l_free, l_min, l_max)
                e2 = 2 * err
                moved = False
                if e2 >= dy:
                    err += dy
                    cx += step_x
                    lx += step_x
                    if lx == tile_size:
                        lx = 0
                        tx += 1
                        moved = True
                    elif lx < 0:
                        lx = tile_size - 1
                        tx -= 1
                        moved = True
                if e2 <= dx:
                    err += dx
                    cy += step_y
                    ly += step_y
                    if ly == tile_size:
                        ly = 0
                        ty += 1
                        moved = True
                    elif ly < 0:
                        ly = tile_size - 1
                        ty -= 1
                        moved = True
                if moved:
                    slot = tables[p, ty, tx]
                    owned = slot >= 0 and refcount[slot] == 1
            delta = l_occ if kind[b] == BEAM_HIT else l_free
            old = pool[slot, ly, lx] if slot >= 0 else np.float32(0.0)
            if _changes(old, delta, l_min, l_max):
                if not owned:
                    slot = _writable_slot(
                        pool, pyramid, refcount, free_stack, free_top, tables, p, ty, tx
                    )
                stamps[p, ty, tx] = version
                _write_cell(pool, pyramid, slot, tile_size, lx, ly, delta, l_min, l_max)
    return particles.shape[0], 0


@njit(cache=True, nogil=True)
def dense_log_odds(pool, table, tile_size):
    """Dense float32 (nty T, ntx T) log-odds of one particle's table; unknown tiles are 0."""
    nty, ntx = table.shape
    out = np.zeros((nty * tile_size, ntx * tile_size), dtype=np.float32)
    for ty in range(nty):
        for tx in range(ntx):
            slot = table[ty, tx]
            if slot < 0:
                continue
            out[ty * tile_size : (ty + 1) * tile_size, tx * tile_size : (tx + 1) * tile_size] = (
                pool[slot]
            )
    return out
