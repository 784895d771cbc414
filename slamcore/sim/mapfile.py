"""Reading and writing the true world as a ROS map (YAML + PGM).

Uses ``slamcore.grid.mapio`` when it is importable; otherwise a small reader and writer of the
same format (map_server "trinary" semantics) built on Pillow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

#: ROS OccupancyGrid values at or above this are walls; at or below ``FREE_MAX`` free space.
OCCUPIED_MIN = 65
FREE_MAX = 25


def read_ros_map(yaml_path: Path) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Load a map as ROS int8 (H, W), row 0 at the lowest y: 100 wall, 0 free, -1 unknown.

    Intermediate probabilities (``mode: scale``) are classified with ``OCCUPIED_MIN`` and
    ``FREE_MAX``; everything in between is unknown.
    """
    yaml_path = Path(yaml_path)
    if not yaml_path.is_file():
        raise FileNotFoundError(f"map file not found: {yaml_path}")
    try:
        from slamcore.grid.mapio import load_ros_map_data
    except ImportError:
        data, resolution, origin = _read_trinary(yaml_path)
    else:
        data, metadata = load_ros_map_data(yaml_path)
        resolution, origin = metadata.resolution, tuple(metadata.origin)
    data = np.asarray(data)
    out = np.full(data.shape, -1, dtype=np.int8)
    out[(data >= 0) & (data <= FREE_MAX)] = 0
    out[data >= OCCUPIED_MIN] = 100
    return out, float(resolution), (float(origin[0]), float(origin[1]))


def _read_trinary(yaml_path: Path) -> tuple[np.ndarray, float, tuple[float, float]]:
    from PIL import Image

    meta = yaml.safe_load(yaml_path.read_text())
    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    with Image.open(image_path) as image:
        pixels = np.asarray(image.convert("L"), dtype=np.float64)
    occupancy = pixels / 255.0 if int(meta.get("negate", 0)) else (255.0 - pixels) / 255.0
    data = np.full(pixels.shape, -1, dtype=np.int8)
    data[occupancy > float(meta.get("occupied_thresh", 0.65))] = 100
    data[occupancy < float(meta.get("free_thresh", 0.25))] = 0
    origin = meta.get("origin", [0.0, 0.0, 0.0])
    return np.ascontiguousarray(data[::-1]), float(meta["resolution"]), (origin[0], origin[1])


def write_ros_map(data: np.ndarray, resolution: float, origin, yaml_path: Path) -> list[Path]:
    """Write ROS int8 ``data`` (row 0 at the lowest y) as ``yaml_path`` + a PGM beside it."""
    yaml_path = Path(yaml_path)
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        from slamcore.grid.mapio import save_ros_map_data
    except ImportError:
        pass
    else:
        return list(save_ros_map_data(data, resolution, (origin[0], origin[1], 0.0), yaml_path))
    from PIL import Image

    pixels = np.full(data.shape, 205, dtype=np.uint8)
    pixels[data == 0] = 254
    pixels[data >= OCCUPIED_MIN] = 0
    pgm_path = yaml_path.with_suffix(".pgm")
    Image.fromarray(np.ascontiguousarray(pixels[::-1])).save(pgm_path)
    meta = {
        "image": pgm_path.name,
        "mode": "trinary",
        "resolution": float(resolution),
        "origin": [float(origin[0]), float(origin[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.25,
    }
    yaml_path.write_text(yaml.safe_dump(meta, sort_keys=False))
    return [yaml_path, pgm_path]
