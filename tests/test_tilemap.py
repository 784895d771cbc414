"""Copy-on-write tiled particle maps: ray casting against a dense reference, sharing, growth,
change tracking and checkpoints."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest

from slamcore.engine import _map_kernels
from slamcore.engine.tilemap import TiledMapSet

RES = 0.05
L_OCC, L_FREE, L_MIN, L_MAX = 2.0, -0.7, -4.0, 4.5


def make_maps(n: int, tile_size: int = 16) -> TiledMapSet:
    return TiledMapSet(n, RES, tile_size, L_OCC, L_FREE, L_MIN, L_MAX)


def reference_insert(cells: dict, pose, ranges, angles, range_min, range_max, max_clear):
    """Slow reference: the same beam rules, Bresenham per beam, on a dict of world cells."""
    x, y, th = pose
    inv_res = 1.0 / RES  # the kernel multiplies by the inverse too: same rounding at borders
    sx, sy = math.floor(x * inv_res), math.floor(y * inv_res)
    for r, a in zip(ranges.astype(np.float64), angles, strict=True):
        if math.isnan(r) or r < range_min:
            continue
        hit = not (math.isinf(r) or r >= range_max)
        if not hit:
            if max_clear <= 0:
                continue
            r = min(max_clear, range_max)
        ex = math.floor((x + r * math.cos(th + a)) * inv_res)
        ey = math.floor((y + r * math.sin(th + a)) * inv_res)
        line = bresenham(sx, sy, ex, ey)
        for cell in line[:-1]:
            cells[cell] = min(max(cells.get(cell, 0.0) + L_FREE, L_MIN), L_MAX)
        delta = L_OCC if hit else L_FREE
        cells[line[-1]] = min(max(cells.get(line[-1], 0.0) + delta, L_MIN), L_MAX)


def bresenham(x0, y0, x1, y1):
    cells = []
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx, sy = (1 if x0 < x1 else -1), (1 if y0 < y1 else -1)
    err = dx + dy
    while True:
        cells.append((x0, y0))
        if x0 == x1 and y0 == y1:
            return cells
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x0 += sx
        if e2 <= dx:
            err += dx
            y0 += sy


def dense_from_cells(cells: dict, maps: TiledMapSet) -> np.ndarray:
    base_x, base_y = (np.array(maps.tile_origin) * maps.tile_size).tolist()
    ntx, nty = maps.shape_tiles
    out = np.zeros((nty * maps.tile_size, ntx * maps.tile_size), dtype=np.float32)
    for (cx, cy), value in cells.items():
        out[cy - base_y, cx - base_x] = value
    return out


def world_cells(maps: TiledMapSet, particle: int) -> dict:
    """Non-zero cells of a particle's map keyed by world cell, independent of table growth."""
    base_x, base_y = (np.array(maps.tile_origin) * maps.tile_size).tolist()
    log_odds = maps.dense_log_odds(particle)
    rows, cols = np.nonzero(log_odds)
    return {
        (c + base_x, r + base_y): float(log_odds[r, c]) for r, c in zip(rows, cols, strict=True)
    }


def random_scan(rng, n_beams=40, bad_fraction=0.2):
    angles = np.sort(rng.uniform(-np.pi, np.pi, n_beams))
    ranges = rng.uniform(0.05, 4.0, n_beams).astype(np.float32)
    bad = rng.random(n_beams) < bad_fraction
    ranges[bad] = rng.choice(np.array([np.nan, np.inf, -np.inf, 0.01, 50.0], np.float32), bad.sum())
    return ranges, angles


def test_ray_casting_into_tiles_equals_dense_reference():
    rng = np.random.default_rng(3)
    maps = make_maps(3)
    reference = [{} for _ in range(3)]
    for _ in range(6):
        poses = np.column_stack(
            (rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3), rng.uniform(-np.pi, np.pi, 3))
        )
        ranges, angles = random_scan(rng)
        maps.insert_scans(poses, ranges, angles, 0.1, 10.0, 3.0)
        for p in range(3):
            reference_insert(reference[p], poses[p], ranges, angles, 0.1, 10.0, 3.0)
    for p in range(3):
        np.testing.assert_allclose(
            maps.dense_log_odds(p), dense_from_cells(reference[p], maps), atol=1e-5
        )


def test_pool_growth_in_the_middle_of_a_scan_processes_every_particle_once():
    rng = np.random.default_rng(4)
    maps = make_maps(4, tile_size=8)  # a 360-degree 8 m scan needs far more than 64 tiles
    angles = np.linspace(-np.pi, np.pi, 180, endpoint=False)
    ranges = np.full(180, 8.0, np.float32)
    poses = np.column_stack((rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4), np.zeros(4)))
    maps.insert_scans(poses, ranges, angles, 0.0, 30.0, 0.0)
    for p in range(4):
        reference = {}
        reference_insert(reference, poses[p], ranges, angles, 0.0, 30.0, 0.0)
        np.testing.assert_allclose(maps.dense_log_odds(p), dense_from_cells(reference, maps))


def test_no_return_beams_never_mark_obstacles():
    maps = make_maps(1)
    angles = np.linspace(-1.5, 1.5, 6)
    ranges = np.array([np.nan, np.inf, -np.inf, 30.0, 99.0, 0.001], np.float32)
    maps.insert_scans(np.zeros((1, 3)), ranges, angles, 0.05, 30.0, 2.0)
    log_odds = maps.dense_log_odds(0)
    assert log_odds.max() <= 0.0
    assert log_odds.min() < 0.0  # +inf, 30 and 99 cleared free space
    cleared = np.count_nonzero(log_odds)
    assert 3 * 28 - 2 <= cleared <= 3 * 41  # three rays of 2 m at 5 cm cells, any direction


def test_returns_beyond_usable_range_only_clear():
    maps = make_maps(1)
    ranges = np.array([1.0, 4.0], np.float32)
    maps.insert_scans(np.zeros((1, 3)), ranges, np.array([0.0, 1.5]), 0, 30, 0, usable_range=2.0)
    reference = {}
    reference_insert(reference, (0.0, 0.0, 0.0), ranges[:1], np.zeros(1), 0, 30, 0)
    reference_insert(reference, (0.0, 0.0, 0.0), np.array([np.inf]), np.array([1.5]), 0, 30, 2)
    np.testing.assert_allclose(maps.dense_log_odds(0), dense_from_cells(reference, maps))


def test_clearing_is_off_when_max_clear_range_is_zero():
    maps = make_maps(1)
    maps.insert_scans(np.zeros((1, 3)), np.array([np.inf], np.float32), np.zeros(1), 0, 30, 0)
    assert not np.any(maps.dense_log_odds(0))


def test_one_beam_and_empty_scan_and_empty_particle_list():
    maps = make_maps(2)
    maps.insert_scans(np.zeros((2, 3)), np.zeros(0, np.float32), np.zeros(0), 0, 30, 5)
    maps.insert_scans(np.zeros((2, 3)), np.array([1.0], np.float32), np.zeros(1), 0, 30, 5,
                      particles=np.array([], dtype=int))  # fmt: skip
    assert maps.n_live_tiles == 0
    maps.insert_scans(np.zeros((2, 3)), np.array([1.0], np.float32), np.zeros(1), 0, 30, 5)
    for p in range(2):
        log_odds = maps.dense_log_odds(p)
        assert np.count_nonzero(log_odds > 0) == 1
        assert np.count_nonzero(log_odds < 0) == 20  # cells 0..19 free, cell 20 hit


def test_bad_inputs_raise():
    maps = make_maps(2)
    good = np.array([1.0], np.float32), np.zeros(1)
    with pytest.raises(ValueError):
        maps.insert_scans(np.full((2, 3), np.nan), *good, 0, 30, 5)
    with pytest.raises(ValueError):
        maps.insert_scans(np.zeros((3, 3)), *good, 0, 30, 5)
    with pytest.raises(ValueError):
        maps.insert_scans(np.zeros((2, 3)), np.zeros(2, np.float32), np.zeros(3), 0, 30, 5)
    with pytest.raises(ValueError):
        maps.insert_scans(np.zeros((2, 3)), *good, 0, 30, 5, particles=np.array([2]))
    with pytest.raises(ValueError):
        maps.resample(np.array([0, 5]))
    with pytest.raises(ValueError):
        TiledMapSet(2, tile_size=24)


def room_scan(n_beams=180):
    angles = np.linspace(-np.pi, np.pi, n_beams, endpoint=False)
    # distance to the walls of a 6 m x 4 m room centred on the sensor
    with np.errstate(divide="ignore"):
        rx = np.abs(3.0 / np.cos(angles))
        ry = np.abs(2.0 / np.sin(angles))
    return np.minimum(rx, ry).astype(np.float32), angles


def test_writing_one_particle_after_resample_leaves_its_sibling_unchanged():
    maps = make_maps(1)
    ranges, angles = room_scan()
    maps.insert_scans(np.zeros((1, 3)), ranges, angles, 0.0, 30.0, 5.0)
    before = world_cells(maps, 0)
    live_before = maps.n_live_tiles
    maps.resample(np.array([0, 0]))
    assert maps.n_live_tiles == live_before  # children share every tile
    assert np.array_equal(maps.tile_slots(0), maps.tile_slots(1))
    pose = np.array([[0.3, 0.2, 0.1], [0.0, 0.0, 0.0]])
    maps.insert_scans(pose, ranges, angles, 0.0, 30.0, 5.0, particles=np.array([0]))
    assert world_cells(maps, 1) == before
    assert world_cells(maps, 0) != before
    # only the tiles particle 0 wrote were copied
    differing = np.count_nonzero(maps.tile_slots(0) != maps.tile_slots(1))
    assert maps.n_live_tiles == live_before + differing


def test_memory_after_resampling_to_many_particles_is_one_map_plus_tables():
    maps = make_maps(1, tile_size=64)
    ranges, angles = room_scan()
    maps.insert_scans(np.zeros((1, 3)), ranges, angles, 0.0, 30.0, 5.0)
    live = maps.n_live_tiles
    maps.resample(np.zeros(100, dtype=int))
    assert maps.n_live_tiles == live
    tile_bytes = 64 * 64 * 4
    table_bytes = maps._tables.nbytes + maps._stamps.nbytes
    assert maps.memory_bytes() < 2 * 64 * tile_bytes * 4 / 3 + table_bytes + 64 * 16
    # one small scan in every particle duplicates only the tiles it touches
    poses = np.zeros((100, 3))
    short = np.full(8, 0.5, np.float32)
    maps.insert_scans(poses, short, np.linspace(-0.2, 0.2, 8), 0.0, 30.0, 0.0)
    assert maps.n_live_tiles <= live + 100 * 2


def test_tiles_that_no_particle_uses_return_to_the_free_list():
    maps = make_maps(2, tile_size=8)
    ranges, angles = room_scan(90)
    maps.insert_scans(np.array([[0.0, 0, 0], [0.5, 0.5, 0.5]]), ranges, angles, 0, 30, 0)
    total = maps.n_live_tiles
    maps.resample(np.array([0, 0]))
    assert maps.n_live_tiles < total
    capacity = maps._pool.shape[0]
    maps.insert_scans(np.array([[0.0, 0, 0], [0.5, 0.5, 0.5]]), ranges, angles, 0, 30, 0)
    assert maps._pool.shape[0] == capacity  # freed slots were reused, the pool did not grow
    counts = np.bincount(maps._tables[maps._tables >= 0], minlength=capacity)
    np.testing.assert_array_equal(counts, maps._refcount)


def test_world_growth_in_every_direction_keeps_content():
    maps = make_maps(1)
    beam = np.array([1.0], np.float32), np.zeros(1)
    maps.insert_scans(np.zeros((1, 3)), *beam, 0, 30, 0)
    reference = {}
    reference_insert(reference, (0.0, 0.0, 0.0), beam[0], beam[1], 0, 30, 0)
    for pose in [(-20.0, 3.0, 1.0), (15.0, -12.0, 2.0), (4.0, 25.0, -2.5)]:
        maps.insert_scans(np.array([pose]), *beam, 0, 30, 0)
        reference_insert(reference, pose, beam[0], beam[1], 0, 30, 0)
        np.testing.assert_allclose(maps.dense_log_odds(0), dense_from_cells(reference, maps))
    ox, oy = maps.origin
    assert ox <= -20.0 and oy <= -12.0


def test_a_wildly_wrong_pose_raises_instead_of_exhausting_memory():
    maps = make_maps(30, tile_size=32)
    beam = np.array([1.0], np.float32), np.zeros(1)
    maps.insert_scans(np.zeros((30, 3)), *beam, 0, 30, 0)
    far = np.zeros((30, 3))
    far[0, 0] = 1e7
    with pytest.raises(ValueError, match="almost surely wrong"):
        maps.insert_scans(far, *beam, 0, 30, 0)
    assert maps.n_live_tiles == 30  # nothing was written
    maps.insert_scans(np.zeros((30, 3)) + 100.0, *beam, 0, 30, 0)  # a big but sane jump
    assert maps.n_live_tiles == 30 + 30 * 2  # the beam at x = 100 m crosses a tile border


def test_max_pyramid_equals_block_maxima_of_the_cells():
    rng = np.random.default_rng(5)
    maps = make_maps(2, tile_size=16)
    for _ in range(8):  # overlapping scans: free space passes over earlier hits
        poses = np.column_stack(
            (rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2), rng.uniform(-3, 3, 2))
        )
        maps.insert_scans(poses, *random_scan(rng, 60, 0.1), 0.1, 10.0, 3.0)
    pool, pyramid, tables, _, _, _ = maps.kernel_view()
    size = maps.tile_size
    for slot in np.flatnonzero(maps._refcount > 0):
        cells = np.maximum(pool[slot], 0.0)
        for level in range(1, 4):
            block = 1 << level
            side = size // block
            expected = cells.reshape(side, block, side, block).max(axis=(1, 3)).ravel()
            start = _map_kernels.pyramid_offset(size, level)
            np.testing.assert_array_equal(pyramid[slot, start : start + side * side], expected)


def test_changed_tiles_reports_written_tiles_and_everything_after_a_switch():
    maps = make_maps(2)
    ranges, angles = room_scan(60)
    maps.insert_scans(np.zeros((2, 3)), ranges, angles, 0, 30, 0)
    version = maps.version
    beam = np.array([0.4], np.float32), np.zeros(1)
    maps.insert_scans(np.zeros((2, 3)), *beam, 0, 30, 0, particles=np.array([1]))
    assert maps.version > version
    assert maps.changed_tiles(0, version) == []
    assert maps.changed_tiles(1, version) == [(0, 0)]
    all_tiles = set(maps.changed_tiles(0, 0))
    written = np.argwhere(maps.tile_slots(0) >= 0)
    otx, oty = maps.tile_origin
    assert all_tiles == {(int(c) + otx, int(r) + oty) for r, c in written}
    version = maps.version
    maps.resample(np.array([0, 0]))
    assert maps.changed_tiles(0, version) == []  # kept its own map
    assert maps.changed_tiles(1, version) is None  # took particle 0's map


def test_state_dict_round_trip_continues_identically():
    rng = np.random.default_rng(6)
    maps = make_maps(3)
    ranges, angles = random_scan(rng)
    maps.insert_scans(rng.uniform(-1, 1, (3, 3)), ranges, angles, 0.1, 10.0, 3.0)
    maps.resample(np.array([0, 0, 2]))
    buffer = io.BytesIO()
    np.savez(buffer, **maps.state_dict())
    buffer.seek(0)
    restored = TiledMapSet.from_state_dict(dict(np.load(buffer)))
    poses = rng.uniform(-1, 1, (3, 3))
    ranges, angles = random_scan(rng)
    for m in (maps, restored):
        m.insert_scans(poses, ranges, angles, 0.1, 10.0, 3.0)
    assert restored.version == maps.version
    assert restored.tile_origin == maps.tile_origin
    for p in range(3):
        np.testing.assert_array_equal(restored.dense_log_odds(p), maps.dense_log_odds(p))
        assert restored.changed_tiles(p, 1) == maps.changed_tiles(p, 1)
    _, pyramid_a, _, _, _, _ = maps.kernel_view()
    _, pyramid_b, tables_b, _, _, _ = restored.kernel_view()
    _, _, tables_a, _, _, _ = maps.kernel_view()
    for p in range(3):
        for a, b in zip(tables_a[p].ravel(), tables_b[p].ravel(), strict=True):
            if a >= 0:
                np.testing.assert_array_equal(pyramid_a[a], pyramid_b[b])


def test_to_grid_exports_the_particle_map():
    maps = make_maps(1)
    ranges, angles = room_scan(90)
    maps.insert_scans(np.array([[0.12, -0.3, 0.0]]), ranges, angles, 0, 30, 0)
    grid = maps.to_grid(0)
    np.testing.assert_array_equal(grid.log_odds, maps.dense_log_odds(0))
    assert grid.origin[0] == pytest.approx(maps.origin[0])
    assert grid.origin[1] == pytest.approx(maps.origin[1])
    col, row = grid.world_to_cell(3.12, -0.3)  # the wall straight ahead
    assert grid.log_odds[row, col] > 0


def test_an_empty_map_set_exports_an_empty_grid_and_no_changes():
    maps = make_maps(2)
    grid = maps.to_grid(1)
    assert grid.log_odds.shape == (0, 0)
    assert maps.changed_tiles(0, 0) == []
    assert maps.n_live_tiles == 0
    restored = TiledMapSet.from_state_dict(maps.state_dict())
    assert restored.n_particles == 2 and restored.n_live_tiles == 0
    with pytest.raises(IndexError):
        maps.to_grid(2)


def test_tile_size_changes_memory_layout_but_not_the_map():
    rng = np.random.default_rng(9)
    small, large = make_maps(2, tile_size=8), make_maps(2, tile_size=64)
    for _ in range(5):
        poses = np.column_stack(
            (rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2))
        )
        scan = random_scan(rng, 50)
        for maps in (small, large):
            maps.insert_scans(poses, *scan, 0.1, 10.0, 3.0)
            maps.resample(np.array([1, 0]))
    for p in range(2):
        assert world_cells(small, p) == world_cells(large, p)


def test_memory_breakdown_counts_shared_and_exclusive_tiles():
    maps = make_maps(3)
    ranges, angles = room_scan(60)
    maps.insert_scans(np.zeros((3, 3)), ranges, angles, 0, 30, 0, particles=np.array([0]))
    before = maps.memory_breakdown()
    assert before["shared_tiles"] == 0 and before["exclusive_tiles"] > 0
    maps.resample(np.array([0, 0, 0]))
    after = maps.memory_breakdown()
    assert after["shared_tiles"] == before["exclusive_tiles"] and after["exclusive_tiles"] == 0
    assert after["shared_bytes"] == after["shared_tiles"] * after["tile_bytes"]


def test_a_scan_that_changes_nothing_copies_no_shared_tile():
    maps = make_maps(2)
    ranges, angles = room_scan(60)
    for _ in range(12):  # saturate free space and walls at the clamps
        maps.insert_scans(np.zeros((2, 3)), ranges, angles, 0, 30, 0, particles=np.array([0]))
    maps.resample(np.array([0, 0]))
    shared = maps.memory_breakdown()["shared_tiles"]
    maps.insert_scans(np.zeros((2, 3)), ranges, angles, 0, 30, 0)
    assert maps.memory_breakdown()["shared_tiles"] == shared  # nothing changed, nothing copied
    assert np.array_equal(maps.dense_log_odds(0), maps.dense_log_odds(1))


def test_max_free_range_clears_near_the_sensor_and_still_marks_a_far_end_point():
    far = np.array([30.0], np.float32), np.zeros(1)
    limited, full = make_maps(1), make_maps(1)
    limited.insert_scans(np.zeros((1, 3)), *far, 0, 80, 0, max_free_range=5.0)
    full.insert_scans(np.zeros((1, 3)), *far, 0, 80, 0)
    grid = limited.to_grid(0)
    col, row = grid.world_to_cell(30.0 + RES / 2, RES / 2)
    assert grid.log_odds[row, col] > 0  # the far wall is there
    near_col, _ = grid.world_to_cell(4.0, RES / 2)
    mid_col, _ = grid.world_to_cell(15.0, RES / 2)
    assert grid.log_odds[row, near_col] < 0 and grid.log_odds[row, mid_col] == 0
    assert limited.n_live_tiles < full.n_live_tiles / 3  # no tiles along the unseen stretch
