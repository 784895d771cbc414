"""slamcore._memory: in-place row gathers, the process's memory figures, malloc and LLVM pages.

No test asserts a size in MB (they depend on the machine); each checks behaviour that a wrong
implementation would break.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from slamcore._memory import (
    gather_rows,
    pin_malloc_thresholds,
    process_memory,
    release_code_pages,
)
from slamcore.engine.tilemap import TiledMapSet

linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux /proc only")


@pytest.mark.parametrize("seed", range(40))
def test_gather_rows_equals_fancy_indexing_and_writes_in_place(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    array = rng.integers(-5, 1000, size=(n, 3, 4)).astype(np.int64)
    if seed % 2:  # sorted, as systematic resampling gives them
        parents = np.sort(rng.integers(0, n, size=n))
    else:  # any order, with cycles
        parents = rng.integers(0, n, size=n)
    expected = array[parents].copy()
    result = gather_rows(array, parents)
    assert result is array
    np.testing.assert_array_equal(result, expected)


@pytest.mark.parametrize("parents", [[1, 0], [2, 0, 1], [1, 0, 3, 2], [1, 2, 0, 0], [0, 0, 0]])
def test_gather_rows_resolves_cycles(parents):
    array = np.arange(len(parents) * 2, dtype=np.int32).reshape(len(parents), 2)
    expected = array[parents].copy()
    np.testing.assert_array_equal(gather_rows(array, np.array(parents)), expected)


def test_gather_rows_to_another_count_returns_a_new_array():
    array = np.arange(6).reshape(3, 2)
    result = gather_rows(array, np.array([2, 2, 0, 1]))
    np.testing.assert_array_equal(result, [[4, 5], [4, 5], [0, 1], [2, 3]])
    np.testing.assert_array_equal(array, np.arange(6).reshape(3, 2))


def test_resampled_maps_are_the_parents_maps():
    rng = np.random.default_rng(3)
    maps = TiledMapSet(6, resolution=0.1, tile_size=8)
    angles = np.linspace(-1.5, 1.5, 31)
    poses = np.column_stack((rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 6), rng.uniform(-3, 3, 6)))
    maps.insert_scans(poses, rng.uniform(0.5, 4.0, 31).astype(np.float32), angles, 0.1, 10, 0)
    before = [maps.dense_log_odds(p) for p in range(6)]
    parents = np.array([4, 0, 0, 1, 5, 4])  # 0 <-> 1 and 4 -> 0 read rows that are rewritten
    maps.resample(parents)
    for child, parent in enumerate(parents):
        np.testing.assert_array_equal(maps.dense_log_odds(child), before[parent])
    maps.insert_scans(poses, np.full(31, 2.0, np.float32), angles, 0.1, 10, 0)  # tiles intact


@linux_only
def test_process_memory_reads_the_kernels_figures():
    memory = process_memory()
    assert set(memory) == {"rss", "peak", "anon", "file"}
    assert 0 < memory["rss"] <= memory["peak"]
    assert memory["anon"] + memory["file"] <= memory["rss"] + 1.0  # + shared memory


@linux_only
def test_pinned_malloc_thresholds_still_free_and_reuse_large_arrays():
    if "glibc" not in " ".join(__import__("platform").libc_ver()):
        pytest.skip("glibc's mallopt only")
    assert pin_malloc_thresholds()
    assert pin_malloc_thresholds()  # idempotent
    for size in (1 << 16, 1 << 20, 1 << 24):
        block = np.ones(size, dtype=np.uint8)
        assert int(block.sum()) == size


@linux_only
def test_kernels_run_and_compile_after_llvm_code_pages_are_released():
    from numba import njit

    def make(offset):
        @njit
        def add(values):
            return values.sum() + offset

        return add

    values = np.arange(10.0)
    assert make(1.0)(values) == 46.0
    released = release_code_pages()
    assert released >= 0.0
    assert make(1.0)(values) == 46.0  # compiled before the release
    assert make(2.0)(values) == 47.0  # LLVM runs again after the release
    assert release_code_pages("no-such-library") == 0.0


def test_releasing_code_pages_leaves_a_replay_unchanged(datasets):
    from slamcore.engine import EngineConfig, build_engine
    from slamcore.engine.replay import replay_log

    log = datasets / "intel" / "intel-910-rawodom.clf"
    config = EngineConfig().with_overrides({"filter": {"particles": 4}})
    trajectories = []
    for release in (False, True):
        engine = build_engine(config, seed=2)
        stats = replay_log(engine, log, max_scans=120, release_code=release)
        assert stats.scans == 120
        trajectories.append(engine.trajectory())
    np.testing.assert_array_equal(trajectories[0], trajectories[1])
