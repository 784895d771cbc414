"""Benchmark of the log reader, the relations metric and the map-error distance transform.

Run: NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/bench/logs_eval.py
"""

from __future__ import annotations

import time

import numpy as np

from slamcore.datasets import datasets_dir
from slamcore.eval._kernels import squared_distance_transform
from slamcore.eval.relations import score_relations
from slamcore.io.carmen import log_trajectory, read_log

FILES = [
    "intel/intel-910-rawodom.clf",
    "intel/intel-corrected.gfs.log",
    "fr079/fr079-corrected.log",
    "aces/aces-corrected.log",
    "mit-csail/csail-406-rawodom.clf",
    "mit-csail/csail-corrected.log",
]


def _best_of(function, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    root = datasets_dir()
    if root is None:
        raise SystemExit("datasets not found (set SLAM_DATASETS)")
    print("| file | MB | lines | scans | read [s] | MB/s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in FILES:
        path = root / name
        reader = read_log(path)
        seconds = _best_of(lambda reader=reader: sum(1 for _ in reader))
        size = path.stat().st_size / 1e6
        print(
            f"| {name} | {size:.2f} | {reader.lines_read} | {reader.counts['FLASER']} | "
            f"{seconds:.3f} | {size / seconds:.1f} |"
        )
    trajectory = log_trajectory(root / "fr079/fr079-corrected.log")
    relations = root / "fr079/fr079.relations"
    seconds = _best_of(lambda: score_relations(trajectory, relations, 1211.40, 0.12))
    print(f"\nrelations metric, fr079 (1685 relations, 4791 poses): {seconds * 1e3:.1f} ms")
    mask = np.random.default_rng(0).random((2000, 2000)) < 0.01
    squared_distance_transform(mask)  # compile / load from cache
    seconds = _best_of(lambda: squared_distance_transform(mask))
    print(f"exact EDT of a 2000 x 2000 grid (4 M cells): {seconds * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
