"""Dense scans clear free space along fewer rays (``map.free_ray_spacing``): the kernel against a
slow reference, and the fan still cleared everywhere."""

from __future__ import annotations

import math

import numpy as np

from slamcore.engine import _map_kernels as kernels
from slamcore.engine.tilemap import TiledMapSet

RES = 0.05


def _bresenham(x0, y0, x1, y1):
    """Cells from (x0, y0) up to, not including, (x1, y1): the kernel's all-octant walk."""
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx, sy = (1 if x0 < x1 else -1), (1 if y0 < y1 else -1)
    err, x, y = dx + dy, x0, y0
    while (x, y) != (x1, y1):
        yield x, y
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x += sx
        if e2 <= dx:
            err += dx
            y += sy


def _reference(pose, ranges, angles, spacing, l_occ, l_free, l_min, l_max):
    """Log-odds per world cell {(ix, iy): value} of one scan, one beam after the other."""
    cells: dict[tuple[int, int], float] = {}
    x0, y0 = math.floor(pose[0] / RES), math.floor(pose[1] / RES)
    ends = [
        (math.floor((pose[0] + r * math.cos(pose[2] + a)) / RES),
         math.floor((pose[1] + r * math.sin(pose[2] + a)) / RES))
        for r, a in zip(ranges, angles, strict=True)
    ]  # fmt: skip
    lengths = np.array([math.hypot(x - x0, y - y0) for x, y in ends])
    skips = kernels.free_ray_skips(angles, spacing, lengths if spacing > 0 else None)

    def add(cell, delta):
        value = np.float32(cells.get(cell, 0.0) + delta)
        cells[cell] = float(np.clip(value, np.float32(l_min), np.float32(l_max)))

    for (x1, y1), skip in zip(ends, skips, strict=True):
        ax, ay = x0, y0
        if skip > 0:
            length = math.hypot(x1 - x0, y1 - y0)
            if skip >= length:
                ax, ay = x1, y1
            else:
                ax = x0 + int(round((x1 - x0) * skip / length))
                ay = y0 + int(round((y1 - y0) * skip / length))
        for cell in _bresenham(ax, ay, x1, y1):
            add(cell, l_free)
        add((x1, y1), l_occ)
    return cells


def _dense_scan(n=811, fov=math.radians(270), seed=0):
    rng = np.random.default_rng(seed)
    angles = np.linspace(-fov / 2, fov / 2, n)
    ranges = (2.0 + 3.0 * rng.random(n)).astype(np.float32)
    return ranges, angles


def _as_dict(maps: TiledMapSet) -> dict[tuple[int, int], float]:
    dense = maps.dense_log_odds(0)
    ox, oy = (round(v / RES) for v in maps.origin)
    iy, ix = np.nonzero(dense)
    return {(int(x + ox), int(y + oy)): float(dense[y, x]) for y, x in zip(iy, ix, strict=True)}


def test_the_skips_keep_the_cleared_rays_within_the_spacing_at_every_distance():
    _, angles = _dense_scan()
    inc = angles[1] - angles[0]
    for spacing in (0.5, 1.0, 2.0):
        skips = kernels.free_ray_skips(angles, spacing)
        assert skips[0] == skips[-1] == 0.0 and skips.max() > 0
        for r in np.linspace(1.0, 400.0, 200):  # cells from the sensor
            active = np.flatnonzero(skips < r)
            assert active[0] == 0 and active[-1] == angles.size - 1
            # Beyond spacing / inc every beam is a ray: the beams' own gap, as without skips.
            assert np.diff(active).max() * inc * r <= max(spacing, inc * r) + 1e-9, (spacing, r)
    assert not kernels.free_ray_skips(angles, 0.0).any()
    uneven = np.concatenate((angles[:10], angles[10:] + 0.01))
    assert not kernels.free_ray_skips(uneven, 1.0).any()


def test_the_kernel_matches_the_reference_walk():
    ranges, angles = _dense_scan(seed=1)
    pose = np.array([0.37, -0.21, 0.4])
    for spacing in (0.0, 1.0):
        maps = TiledMapSet(1, RES, 32, free_ray_spacing=spacing)
        maps.insert_scans(pose[None], ranges, angles, 0.0, 30.0, 0.0)
        want = _reference(pose, ranges, angles, spacing, maps.l_occ, maps.l_free, maps.l_min,
                          maps.l_max)  # fmt: skip
        got = _as_dict(maps)
        assert got.keys() == {cell for cell, value in want.items() if value != 0.0}
        for cell, value in got.items():
            assert value == np.float32(want[cell]), cell


def test_almost_every_cell_the_full_scan_clears_is_still_cleared():
    ranges, angles = _dense_scan(seed=2)  # ragged: every beam's length at random
    full = TiledMapSet(1, RES, 32)
    sparse = TiledMapSet(1, RES, 32, free_ray_spacing=0.5)
    pose = np.array([[0.12, 0.08, 0.0]])
    for maps in (full, sparse):
        maps.insert_scans(pose, ranges, angles, 0.0, 30.0, 0.0)
    cleared_full, cleared_sparse = _as_dict(full), _as_dict(sparse)
    free_full = {c for c, v in cleared_full.items() if v < 0}
    free_sparse = {c for c, v in cleared_sparse.items() if v < 0}
    missed = free_full - free_sparse
    # Bresenham lines half a cell apart still step past a few cells that the twice as dense
    # full fan touches (2.2 % here; 5.5 % at spacing 1.0); later scans clear them.
    assert len(missed) <= 0.03 * len(free_full), (len(missed), len(free_full))
    # Near the sensor too (three misses already reach l_min).
    near = (2, 1)
    assert cleared_full[near] == cleared_sparse[near] == np.float32(full.l_min)
