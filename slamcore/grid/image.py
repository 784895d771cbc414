"""PNG pictures of occupancy grids (for people: map files are in :mod:`slamcore.grid.mapio`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from slamcore.grid.occupancy import OccupancyGrid
from slamcore.grid.pixels import occupancy_to_image

__all__ = ["render_grid", "save_png", "UNKNOWN_RGB", "TRAJECTORY_RGB"]

UNKNOWN_RGB = (205, 205, 205)
"""Colour of never-observed cells, the grey of a ROS map."""
TRAJECTORY_RGB = (214, 39, 40)


def render_grid(
    grid: OccupancyGrid,
    *,
    style: str = "shaded",
    crop: bool = False,
    trajectory: np.ndarray | None = None,
    scale: int = 1,
) -> Image.Image:
    """Render ``grid`` as an RGB image, north (highest y) up.

    Parameters
    ----------
    style : "shaded" or "trinary"
        shaded: unknown cells grey (205); free evidence lightens a cell to white at ``l_min``,
        occupied evidence darkens it to black at ``l_max``, linearly in log-odds.
        trinary: exactly the pixels of the saved PGM (0 / 205 / 254).
    crop : bool
        Cut the picture to the observed cells plus a 10-cell margin.
    trajectory : (n, 2) or (n, 3) array, optional
        World positions (m) drawn as a red line over the map.
    scale : int
        Each cell becomes ``scale`` x ``scale`` pixels.
    """
    if style not in ("shaded", "trinary"):
        raise ValueError(f"style must be 'shaded' or 'trinary', got {style!r}")
    if int(scale) < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    if crop:
        grid = grid.cropped(margin=10)
    if grid.width == 0 or grid.height == 0:
        return Image.new("RGB", (1, 1), UNKNOWN_RGB)
    if style == "trinary":
        image = occupancy_to_image(grid.to_ros()).convert("RGB")
    else:
        # Linear in log-odds on each side of "unknown": free evidence lightens the unknown
        # grey towards white (at l_min), occupied evidence darkens it towards black (at l_max).
        log_odds = grid.log_odds.astype(np.float64)
        unknown = float(UNKNOWN_RGB[0])
        lighter = unknown + (255.0 - unknown) * np.clip(log_odds / grid.l_min, 0.0, 1.0)
        darker = unknown * (1.0 - np.clip(log_odds / grid.l_max, 0.0, 1.0))
        grey = np.rint(np.where(log_odds < 0.0, lighter, darker)).astype(np.uint8)
        rgb = np.repeat(grey[:, :, None], 3, axis=2)
        image = Image.fromarray(np.ascontiguousarray(rgb[::-1]), mode="RGB")
    scale = int(scale)
    if scale > 1:
        image = image.resize((image.width * scale, image.height * scale), Image.Resampling.NEAREST)
    if trajectory is not None and len(trajectory) > 1:
        points = np.asarray(trajectory, dtype=np.float64)[:, :2]
        col, row = grid.world_to_cell(points[:, 0], points[:, 1])
        pixels = [
            ((c + 0.5) * scale, (grid.height - 1 - r + 0.5) * scale)
            for c, r in zip(col.tolist(), row.tolist(), strict=True)
        ]
        ImageDraw.Draw(image).line(pixels, fill=TRAJECTORY_RGB, width=max(1, scale))
    return image


def save_png(
    grid: OccupancyGrid,
    path: str | Path,
    *,
    style: str = "shaded",
    crop: bool = False,
    trajectory: np.ndarray | None = None,
    scale: int = 1,
) -> Path:
    """Write ``grid`` as a PNG picture (see :func:`render_grid`); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    render_grid(grid, style=style, crop=crop, trajectory=trajectory, scale=scale).save(
        path, format="PNG"
    )
    return path
