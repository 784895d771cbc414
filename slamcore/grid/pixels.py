"""ROS occupancy values as map image pixels, the way nav2's map saver writes them.

Shared by the map files (:mod:`slamcore.grid.mapio`) and the PNG pictures
(:mod:`slamcore.grid.image`), which draws the trinary style with exactly the saved pixels.
"""

from __future__ import annotations

import numpy as np
from PIL import Image

__all__ = ["MODES", "FREE_PIXEL", "OCCUPIED_PIXEL", "UNKNOWN_PIXEL", "occupancy_to_image"]

MODES = ("trinary", "scale", "raw")
"""The map YAML's ``mode`` values (ROS map_server / nav2)."""
FREE_PIXEL, OCCUPIED_PIXEL, UNKNOWN_PIXEL = 254, 0, 205
"""Trinary pixel values of free, occupied and unknown cells."""


def occupancy_to_image(
    data: np.ndarray,
    mode: str = "trinary",
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
) -> Image.Image:
    """Render ROS values (int, (H, W), row 0 = lowest y) as nav2's map saver would.

    trinary: "L" image of 0 / 205 / 254. scale: "LA" image, grey ``(100 - v) / 100`` and
    unknown fully transparent. raw: "L" image of ``v`` itself, unknown 255.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not 0.0 <= free_thresh < occupied_thresh <= 1.0:
        raise ValueError(
            f"need 0 <= free_thresh < occupied_thresh <= 1, got {free_thresh}, {occupied_thresh}"
        )
    values = np.asarray(data).astype(np.int16)[::-1]
    if values.ndim != 2:
        raise ValueError(f"occupancy data must be 2-D (height, width), got shape {values.shape}")
    unknown = (values < 0) | (values > 100)
    if mode == "trinary":
        pixels = np.full(values.shape, UNKNOWN_PIXEL, dtype=np.uint8)
        pixels[~unknown & (values <= round(free_thresh * 100.0))] = FREE_PIXEL
        pixels[~unknown & (values >= round(occupied_thresh * 100.0))] = OCCUPIED_PIXEL
        return Image.fromarray(np.ascontiguousarray(pixels), mode="L")
    if mode == "raw":
        pixels = np.where(unknown, 255, values).astype(np.uint8)
        return Image.fromarray(np.ascontiguousarray(pixels), mode="L")
    grey = np.rint((100.0 - np.clip(values, 0, 100)) / 100.0 * 255.0)
    grey = np.where(unknown, 128, grey).astype(np.uint8)
    alpha = np.where(unknown, 0, 255).astype(np.uint8)
    return Image.fromarray(np.ascontiguousarray(np.stack((grey, alpha), axis=2)), mode="LA")
