"""PNG pictures of a world with its route and, optionally, a driven trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from slamcore.sim.world import World

_WALL = (40, 44, 52)
_FREE = (250, 250, 247)
_UNKNOWN = (205, 205, 205)
_ROUTE = (30, 110, 220)
_TRAJECTORY = (220, 60, 40)
_START = (20, 160, 70)


def render_world(
    world: World, path: str | Path, trajectory: np.ndarray | None = None, max_width_px: int = 2400
) -> Path:
    """Save ``world`` as a PNG: walls dark, free space light, the route blue (start green),
    ``trajectory`` ((n, >=2) x, y in m) red. Returns the path."""
    image = np.empty((world.height, world.width, 3), dtype=np.uint8)
    image[:] = _FREE
    if world.traversable is not None:
        image[~world.traversable] = _UNKNOWN
    image[world.occupied] = _WALL
    picture = Image.fromarray(np.ascontiguousarray(image[::-1]))
    scale = min(1.0, max_width_px / world.width)
    if scale < 1.0:
        size = (max(int(world.width * scale), 1), max(int(world.height * scale), 1))
        picture = picture.resize(size, Image.Resampling.BOX)
    draw = ImageDraw.Draw(picture)
    px_per_m = scale / world.resolution

    def pixels(points: np.ndarray) -> list[tuple[float, float]]:
        x = (points[:, 0] - world.origin[0]) * px_per_m
        y = picture.height - (points[:, 1] - world.origin[1]) * px_per_m
        return list(zip(x.tolist(), y.tolist(), strict=True))

    line = max(int(round(0.06 * px_per_m)), 1)
    if world.route.shape[0] >= 2:
        draw.line(pixels(world.route), fill=_ROUTE, width=line, joint="curve")
    if trajectory is not None and len(trajectory) >= 2:
        draw.line(pixels(np.asarray(trajectory)[:, :2]), fill=_TRAJECTORY, width=max(line // 2, 1))
    if world.route.shape[0]:
        (sx, sy), radius = pixels(world.route[:1])[0], 0.25 * px_per_m
        draw.ellipse((sx - radius, sy - radius, sx + radius, sy + radius), fill=_START)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    picture.save(path)
    return path
