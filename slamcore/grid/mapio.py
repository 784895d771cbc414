"""ROS map_server / nav2 map files: a YAML description and a PGM (or PNG) image.

The YAML keys are those of ROS ``map_server`` and nav2 ``map_io``::

    image: name.pgm            # relative to the YAML's folder, or absolute
    mode: trinary              # trinary (default) | scale | raw
    resolution: 0.05           # m per pixel
    origin: [x, y, yaw]        # pose of the LOWER-LEFT pixel (m, m, rad CCW)
    negate: 0                  # 1: black is free, white occupied
    occupied_thresh: 0.65
    free_thresh: 0.196

Loading follows nav2 ``map_io.cpp`` (``loadMapFromFile``) pixel for pixel: the shade is the mean of
the colour channels over 255, plus the alpha channel in trinary mode when the image has one;
``occ = 1 - shade`` (``shade`` if negate). trinary: ``occ > occupied_thresh`` -> 100,
``occ < free_thresh`` -> 0, else -1. scale: a pixel that is not fully opaque -> -1, then the same
two thresholds, and in between ``rint(100 (occ - free) / (occupied - free))``. raw: the pixel value
``round(255 shade)`` itself if it is in 0..100, else -1 (negate is ignored). The top image row is
the highest y, so rows are flipped into the grid's bottom-up order.

Saving follows nav2 ``saveMapToFile``: a cell's ROS value ``v`` becomes 0 (black, occupied) when
``v >= rint(100 occupied_thresh)``, 254 (free) when ``0 <= v <= rint(100 free_thresh)``, and 205
(unknown) otherwise, with thresholds 0.65 / 0.25. One deliberate difference: nav2 also writes
``free_thresh: 0.25`` into the YAML, and then its own loader reads the unknown grey 205
(``occ = 50/255 = 0.196``) as free. Here the trinary YAML says ``free_thresh: 0.196``, the value
ROS 1 ``map_saver`` writes, so that 205 loads as unknown in ROS 1, nav2 and here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from PIL import Image

from slamcore.grid.occupancy import OccupancyGrid
from slamcore.grid.pixels import (
    FREE_PIXEL,
    MODES,
    OCCUPIED_PIXEL,
    UNKNOWN_PIXEL,
    occupancy_to_image,
)

__all__ = [
    "MapMetadata",
    "read_map_yaml",
    "image_to_occupancy",
    "occupancy_to_image",
    "load_ros_map_data",
    "load_ros_map",
    "save_ros_map_data",
    "save_ros_map",
    "MODES",
    "FREE_PIXEL",
    "OCCUPIED_PIXEL",
    "UNKNOWN_PIXEL",
    "TRINARY_YAML_FREE_THRESH",
]

TRINARY_YAML_FREE_THRESH = 0.196
"""``free_thresh`` written with trinary images: 205 (occ 0.19608) stays unknown on loading."""

_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")


@dataclass(frozen=True, slots=True)
class MapMetadata:
    """The content of a map YAML; ``image`` resolved against the YAML's folder."""

    image: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str = "trinary"


def read_map_yaml(yaml_path: str | Path) -> MapMetadata:
    """Parse a map YAML. Raises ``ValueError`` naming the file and the bad key."""
    yaml_path = Path(yaml_path)
    with yaml_path.open("r", encoding="utf-8") as stream:
        try:
            doc = yaml.safe_load(stream)
        except yaml.YAMLError as exc:
            raise ValueError(f"{yaml_path}: not valid YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{yaml_path}: a map YAML must be a mapping of keys to values")
    for key in _REQUIRED_KEYS:
        if key not in doc:
            raise ValueError(f"{yaml_path}: missing key '{key}'")

    def number(key: str) -> float:
        value = doc[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{yaml_path}: '{key}' must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{yaml_path}: '{key}' must be finite, got {value!r}")
        return float(value)

    image = doc["image"]
    if not isinstance(image, str) or not image:
        raise ValueError(f"{yaml_path}: 'image' must be a non-empty file name, got {image!r}")
    image_path = Path(image) if image.startswith("/") else yaml_path.parent / image
    resolution = number("resolution")
    if resolution <= 0.0:
        raise ValueError(f"{yaml_path}: 'resolution' must be > 0, got {resolution}")
    origin = doc["origin"]
    if not isinstance(origin, list | tuple) or len(origin) != 3:
        raise ValueError(f"{yaml_path}: 'origin' must be [x, y, yaw], got {origin!r}")
    try:
        origin_values = tuple(float(v) for v in origin)
    except (TypeError, ValueError):
        raise ValueError(f"{yaml_path}: 'origin' must hold numbers, got {origin!r}") from None
    if not all(math.isfinite(v) for v in origin_values):
        raise ValueError(f"{yaml_path}: 'origin' must be finite, got {origin!r}")
    negate = doc["negate"]
    if isinstance(negate, bool):
        negate_flag = negate
    elif isinstance(negate, int):
        negate_flag = negate != 0
    else:
        raise ValueError(f"{yaml_path}: 'negate' must be 0, 1, true or false, got {negate!r}")
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise ValueError(f"{yaml_path}: 'mode' must be one of {', '.join(MODES)}, got {mode!r}")
    return MapMetadata(
        image=image_path,
        resolution=resolution,
        origin=origin_values,  # type: ignore[arg-type]
        negate=negate_flag,
        occupied_thresh=number("occupied_thresh"),
        free_thresh=number("free_thresh"),
        mode=mode,
    )


def _channels(image: Image.Image) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Colour channels (H, W, c) as integers (no copy to float), the alpha channel or None, and
    the full-scale value (255, or 65535 for 16-bit images)."""
    if image.mode in ("I;16", "I;16B", "I;16L", "I"):
        # PGM and PNG hold no negative or wider values; the clip keeps the table at 2^16 keys.
        values = np.clip(np.asarray(image), 0, 65535).astype(np.uint16)
        return values[:, :, None], None, 65535
    if image.mode == "P":
        image = image.convert("RGBA" if "transparency" in image.info else "RGB")
    elif image.mode == "1":
        image = image.convert("L")
    elif image.mode not in ("L", "LA", "RGB", "RGBA"):
        image = image.convert("RGBA" if "A" in image.mode else "RGB")
    values = np.asarray(image, dtype=np.uint8)
    if values.ndim == 2:
        values = values[:, :, None]
    if image.mode in ("LA", "RGBA"):
        return values[:, :, :-1], values[:, :, -1], 255
    return values, None, 255


def _occupancy_table(keys: np.ndarray, count: float, full_scale: int, metadata: MapMetadata):
    """ROS value (int8) for each channel sum in ``keys``, by nav2's per-pixel formula."""
    shade = keys / count / full_scale
    occ = shade if metadata.negate else 1.0 - shade
    occupied = metadata.occupied_thresh < occ
    free = occ < metadata.free_thresh
    if metadata.mode == "trinary":
        data = np.where(occupied, 100, np.where(free, 0, -1))
    elif metadata.mode == "scale":
        span = metadata.occupied_thresh - metadata.free_thresh
        with np.errstate(divide="ignore", invalid="ignore"):
            between = np.rint((occ - metadata.free_thresh) / span * 100.0)
        data = np.where(occupied, 100, np.where(free, 0, np.nan_to_num(between, nan=-1.0)))
    else:
        percent = np.floor(shade * 255.0 + 0.5)  # std::round of a non-negative number
        data = np.where((percent >= 0) & (percent <= 100), percent, -1)
    return data.astype(np.int8)


def image_to_occupancy(image: Image.Image, metadata: MapMetadata) -> np.ndarray:
    """ROS occupancy values (int8, (H, W), row 0 = lowest y) of a map image, as nav2 reads it.

    A pixel's value depends only on its integer channel sum, so the formula runs once per
    possible sum (a lookup table) and the image is never copied to floating point: memory is
    a few bytes per cell.
    """
    colour, alpha, full_scale = _channels(image)
    # A grey pixel stands for three equal colour channels, as ImageMagick's pixelColor gives it.
    weight = 3 // colour.shape[2]
    key_type = np.uint32 if full_scale > 255 else np.uint16
    keys = colour.sum(axis=2, dtype=key_type)
    if weight != 1:
        keys *= key_type(weight)
    count = 3.0
    if metadata.mode == "trinary" and alpha is not None:
        keys += alpha
        count = 4.0
    table = _occupancy_table(np.arange(int(keys.max(initial=0)) + 1), count, full_scale, metadata)
    data = table[keys[::-1]]
    if metadata.mode == "scale" and alpha is not None:
        data[alpha[::-1] != full_scale] = -1
    return np.ascontiguousarray(data)


def load_ros_map_data(yaml_path: str | Path) -> tuple[np.ndarray, MapMetadata]:
    """Read a map YAML and its image: ROS values int8 (H, W) with row 0 at the lowest y."""
    metadata = read_map_yaml(yaml_path)
    if not metadata.image.is_file():
        raise FileNotFoundError(f"{yaml_path}: map image {metadata.image} does not exist")
    with Image.open(metadata.image) as image:
        image.load()
        return image_to_occupancy(image, metadata), metadata


def load_ros_map(yaml_path: str | Path, **grid_kwargs) -> OccupancyGrid:
    """Load a ROS / nav2 map as an :class:`OccupancyGrid` (see :meth:`OccupancyGrid.from_ros`).

    ``origin_yaw`` of the grid is the YAML's yaw. ``grid_kwargs`` go to the grid's constructor
    (``grow=False`` for a fixed localisation map, hit/miss log-odds...).
    """
    data, metadata = load_ros_map_data(yaml_path)
    return OccupancyGrid.from_ros(data, metadata.resolution, metadata.origin, **grid_kwargs)


def save_ros_map_data(
    data: np.ndarray,
    resolution: float,
    origin: tuple[float, float] | tuple[float, float, float],
    yaml_path: str | Path,
    *,
    mode: str = "trinary",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> tuple[Path, Path]:
    """Write ROS values (int8 (H, W), row 0 = lowest y) as ``name.yaml`` + ``name.pgm``.

    Scale mode writes ``name.png`` (it needs transparency). Returns ``(yaml_path, image_path)``.
    """
    yaml_path = Path(yaml_path)
    if yaml_path.suffix.lower() not in (".yaml", ".yml"):
        raise ValueError(f"map file must end in .yaml, got {yaml_path}")
    if np.asarray(data).size == 0:
        raise ValueError(f"{yaml_path}: cannot save an empty map (0 cells)")
    image = occupancy_to_image(data, mode, occupied_thresh, free_thresh)
    image_path = yaml_path.with_suffix(".png" if mode == "scale" else ".pgm")
    yaml_path.parent.mkdir(parents=True, exist_ok=True)
    image.save(image_path)
    yaw = float(origin[2]) if len(origin) > 2 else 0.0
    document = {
        "image": image_path.name,
        "mode": mode,
        "resolution": float(resolution),
        "origin": [float(origin[0]), float(origin[1]), yaw],
        "negate": 0,
        "occupied_thresh": float(occupied_thresh),
        "free_thresh": TRINARY_YAML_FREE_THRESH if mode == "trinary" else float(free_thresh),
    }
    text = yaml.safe_dump(document, sort_keys=False, default_flow_style=None)
    yaml_path.write_text(text, encoding="utf-8")
    return yaml_path, image_path


def save_ros_map(
    grid: OccupancyGrid,
    yaml_path: str | Path,
    *,
    mode: str = "trinary",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> tuple[Path, Path]:
    """Save ``grid`` as a ROS / nav2 map (``name.yaml`` + ``name.pgm``); see the module notes."""
    return save_ros_map_data(
        grid.to_ros(),
        grid.resolution,
        (grid.origin[0], grid.origin[1], grid.origin_yaw),
        yaml_path,
        mode=mode,
        occupied_thresh=occupied_thresh,
        free_thresh=free_thresh,
    )
