"""Cost of the live stream's map messages on a 2000 x 2000 cell map (100 m x 100 m at 5 cm).

    .venv/bin/python ops/bench/stream_map.py

Times (best of several) the ROS export, the changed-tile diff between two snapshots, and the
encoding of a full map and of a small delta. Prints one line.
"""

from __future__ import annotations

import time

import numpy as np

from server.sessions.tiles import changed_tiles, encode_cells, encode_tiles
from slamcore.grid import OccupancyGrid

SIZE = 2000
TILE = 64


def best_of(function, repeats: int = 5):
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    rng = np.random.default_rng(0)
    grid = OccupancyGrid(0.05, SIZE, SIZE, (0.0, 0.0))
    grid.log_odds[:] = 0.0
    grid.log_odds[500:1500, 500:1500] = -1.0  # a mapped, free area
    grid.log_odds[rng.integers(0, SIZE, 20000), rng.integers(0, SIZE, 20000)] = 2.0  # walls
    export_s, before = best_of(lambda: np.ascontiguousarray(grid.to_ros()))
    after = before.copy()
    after[1000:1010, 1000:1200] = 100  # one new wall segment, 10 x 200 cells
    diff_s, mask = best_of(lambda: changed_tiles(before, after, TILE))
    full_s, full = best_of(lambda: encode_cells(after), 3)
    delta_s, tiles = best_of(lambda: encode_tiles(after, mask, TILE))
    delta_kib = sum(len(tile["data"]) for tile in tiles) / 1024
    print(
        f"{SIZE}x{SIZE} cells: to_ros {export_s * 1e3:.1f} ms; changed_tiles {diff_s * 1e3:.1f} ms "
        f"({int(mask.sum())} tiles); map_full encode {full_s * 1e3:.1f} ms "
        f"({len(full) / 1024:.0f} KiB); map_delta encode {delta_s * 1e3:.2f} ms "
        f"({delta_kib:.1f} KiB)"
    )


if __name__ == "__main__":
    main()
