"""Where one filter update's time goes (issue 12, load): 811-beam scans, 30 particles.

Usage::

    NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/update_profile.py \
        [--world hospital] [--lidar tim781] [--particles 30] [--duration 40] [--seed 0] \
        [--config JSON-OVERRIDES-OF-ENGINECONFIG]

Runs the simulator's robot through the engine exactly as ``engine_sim.py`` does, and times the
parts of every filter update with ``time.perf_counter`` wrappers around the engine's own
methods (numba kernels release the GIL but run in the calling thread, so wall time is the
thread's time on an idle machine). A first 3 s run loads the numba caches and is not counted:

- ``match``: scan matching of every particle against its own map (``ImprovedProposal._match``);
- ``likelihood samples``: the K poses around each mode, weighed (``_log_target``);
- ``proposal, other``: motion sampling, Gaussian fit, weights (rest of ``propose``);
- ``resample``: the particles' and the maps' resampling (tables and reference counts);
- ``ray insertion``: ``TiledMapSet.insert_scans`` into all particle maps; its share spent
  copying shared tiles (copy-on-write) is estimated as (tiles copied) x (the measured time of
  one tile copy, ``cow per tile``);
- ``update, other``: the rest of ``SlamEngine._filter_update`` (tree, loop closing, records).

Tracking scans (no filter update) are reported separately. Prints a Markdown table of the
mean, median and p95 per update (ms) and each part's share of the mean.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict

import numpy as np
from numba import njit

from slamcore.engine import _map_kernels as kernels
from slamcore.engine.build import build_engine
from slamcore.engine.config import EngineConfig
from slamcore.engine.protocol import feed
from slamcore.engine.tilemap import _pyramid_size
from slamcore.sim import LIDAR_PRESETS, Simulator, make_world


class Timers:
    """Accumulates the wall time of wrapped calls into the current update's buckets."""

    def __init__(self) -> None:
        self.current: dict[str, float] = defaultdict(float)
        self.updates: list[dict[str, float]] = []
        self.tracking: list[float] = []

    def wrap(self, owner, name: str, bucket: str) -> None:
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            started = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.current[bucket] += time.perf_counter() - started

        setattr(owner, name, timed)


@njit(cache=False, nogil=True)
def _copy_tiles(pool, pyramid, refcount, free_stack, free_top, tables, repeat):
    for _ in range(repeat):
        tables[0, 0, 0] = 0
        refcount[0] = 2
        kernels._writable_slot(pool, pyramid, refcount, free_stack, free_top, tables, 0, 0, 0)


def cow_seconds_per_tile(tile_size: int, repeat: int = 20000) -> float:
    """Wall time of one copy-on-write tile copy (cells and pyramid), measured inside numba."""
    # Touched (ones) memory: the engine reuses freed slots, whose pages are resident already.
    pool = np.ones((repeat + 2, tile_size, tile_size), dtype=np.float32)
    pyramid = np.ones((repeat + 2, _pyramid_size(tile_size)), dtype=np.float32)
    refcount = np.full(repeat + 2, 2, dtype=np.int32)
    tables = np.zeros((1, 1, 1), dtype=np.int32)

    def fresh_stack():
        return np.arange(repeat + 1, 0, -1, dtype=np.int32), np.array([repeat + 1], np.int64)

    _copy_tiles(pool, pyramid, refcount, *fresh_stack(), tables, 10)  # compile
    stack, top = fresh_stack()
    started = time.perf_counter()
    _copy_tiles(pool, pyramid, refcount, stack, top, tables, repeat)
    return (time.perf_counter() - started) / repeat


def profile(
    world: str, lidar: str, particles: int, duration: float, seed: int, overrides: dict
) -> dict:
    sim = Simulator(make_world(world, seed=0), lidar=LIDAR_PRESETS[lidar], seed=seed)
    config = EngineConfig().with_overrides({"filter": {"particles": particles}, **overrides})
    engine = build_engine(config, sim.laser_spec, seed)
    timers = Timers()
    proposal, maps = engine.proposal, engine.maps
    timers.wrap(proposal, "_match", "match")
    timers.wrap(proposal, "_log_target", "likelihood samples")
    timers.wrap(proposal, "propose", "proposal")
    timers.wrap(maps, "insert_scans", "ray insertion")
    timers.wrap(maps, "resample", "resample")
    timers.wrap(engine.particle_set, "resample", "resample")
    timers.wrap(engine, "_filter_update", "update")
    copies = []
    original_insert = maps.insert_scans

    visits = []

    def counted_insert(*args, **kwargs):
        live_before = maps.n_live_tiles
        result = original_insert(*args, **kwargs)
        copies.append(maps.n_live_tiles - live_before)  # slots taken: copies + new tiles
        visits.append(cell_visits(maps, *args[:6]))
        return result

    maps.insert_scans = counted_insert
    seen = 0
    for event in sim.stream(duration_s=duration):
        started = time.perf_counter()
        estimate = feed(engine, event.message)
        if event.kind != "scan":
            continue
        elapsed = time.perf_counter() - started
        seen += 1
        if timers.current.get("update"):
            timers.current["scan"] = elapsed
            timers.updates.append(dict(timers.current))
        elif estimate is not None and seen > 1:
            timers.tracking.append(elapsed)
        timers.current = defaultdict(float)
    return {
        "updates": timers.updates[1:],
        "tracking": timers.tracking,
        "copies": copies[1:],
        "visits": np.array(visits[1:], dtype=np.float64).reshape(-1, 2),
    }


def cell_visits(maps, poses, ranges, angles, range_min, range_max, max_clear) -> tuple[int, int]:
    """Bresenham steps of one insertion over all particles (one per cell a line visits), and
    those on lines of at most 2 m (40 cells at 5 cm)."""
    selected = np.arange(maps.n_particles, dtype=np.int64)
    start, end, kind = kernels.beam_end_cells(
        np.ascontiguousarray(poses, dtype=np.float64), np.asarray(ranges, dtype=np.float32),
        np.asarray(angles, dtype=np.float64), float(range_min), float(range_max),
        float(max_clear), 0.0, maps.resolution, selected,
    )  # fmt: skip
    steps = np.abs(end - start[:, None, :]).max(axis=2)[:, kind != kernels.BEAM_SKIP]
    near = round(2.0 / maps.resolution)
    return int(steps.sum()), int(steps[steps <= near].sum())


def table(result: dict, cow_per_tile: float) -> str:
    updates = result["updates"]

    def column(key):
        return np.array([u.get(key, 0.0) for u in updates]) * 1e3

    total = column("update")
    match, samples, proposal = column("match"), column("likelihood samples"), column("proposal")
    insertion, resample = column("ray insertion"), column("resample")
    # Slots an insertion takes = tiles copied (shared ones written) or created (first seen).
    copies = np.array(result["copies"][: len(updates)], dtype=np.float64)
    cow = copies * cow_per_tile * 1e3
    rows = [
        ("match (every particle)", match),
        ("likelihood samples (K per particle)", samples),
        ("proposal, other", proposal - match - samples),
        ("resample (particles + maps)", resample),
        ("ray insertion, tracing", insertion - cow),
        ("ray insertion, copy-on-write (estimated)", cow),
        ("update, other", total - proposal - insertion - resample),
        ("whole update", total),
    ]
    lines = [
        "| part | mean ms | median ms | p95 ms | share of mean |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for name, values in rows:
        lines.append(
            f"| {name} | {values.mean():.2f} | {np.median(values):.2f} | "
            f"{np.percentile(values, 95):.2f} | {values.mean() / total.mean():.0%} |"
        )
    tracking = np.array(result["tracking"]) * 1e3
    visits = result["visits"][: len(updates)]
    per_visit = insertion.sum() * 1e6 / visits[:, 0].sum()
    lines.append(
        f"\nray insertion: {visits[:, 0].mean():.0f} cell visits per update (all particles), "
        f"{visits[:, 1].sum() / visits[:, 0].sum():.0%} of them on lines of at most 2 m; "
        f"{per_visit:.1f} ns per visit"
    )
    lines.append(
        f"{len(updates)} updates; tiles copied or created per update: mean {copies.mean():.0f} "
        f"(one copy {cow_per_tile * 1e6:.2f} us); tracking scans: {tracking.size}, "
        f"mean {tracking.mean():.2f} ms, p95 {np.percentile(tracking, 95):.2f} ms"
    )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--world", default="hospital")
    parser.add_argument("--lidar", default="tim781")
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--duration", type=float, default=40.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--config", default="{}", help="JSON overrides of EngineConfig")
    args = parser.parse_args()
    overrides = json.loads(args.config)
    run = (args.world, args.lidar, args.particles)
    profile(*run, 3.0, args.seed, overrides)  # numba caches, imports
    result = profile(*run, args.duration, args.seed, overrides)
    print(table(result, cow_seconds_per_tile(32)))


if __name__ == "__main__":
    main()
