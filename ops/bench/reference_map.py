"""Map of a CARMEN log built from its logged laser poses (FLASER ``x y theta``), for comparison.

In the shared datasets those poses are GMapping's corrected trajectory, so the picture is
"the map GMapping's poses give". This is an evaluation aid only: the engine never reads them.

Usage: ``.venv/bin/python ops/bench/reference_map.py intel/intel-910-rawodom.clf out.png``
"""

from __future__ import annotations

import sys
from pathlib import Path

from slamcore.datasets import datasets_dir
from slamcore.grid import OccupancyGrid
from slamcore.grid.image import save_png
from slamcore.io.carmen import read_log


def main() -> None:
    log, out = Path(sys.argv[1]), Path(sys.argv[2])
    if not log.exists():
        log = datasets_dir() / log
    grid = OccupancyGrid(resolution=0.05, width=0, height=0, origin=(0.0, 0.0))
    for rec in read_log(log):
        if rec.kind == "laser" and rec.logged_pose is not None:
            grid.insert_scan(rec.logged_pose, rec.message)
    save_png(grid, out, crop=True)
    print(f"{out}: {grid.width} x {grid.height} cells")


if __name__ == "__main__":
    main()
