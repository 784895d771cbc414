"""Small maps for the localization tests."""

from __future__ import annotations

import numpy as np

from slamcore.grid import OccupancyGrid


def walled_room(
    half_size: float = 4.0, resolution: float = 0.1, origin: tuple[float, float] = (0.0, 0.0)
) -> OccupancyGrid:
    """A free square of side ``2 half_size`` (m) inside a one-cell wall, as a ROS map."""
    cells = int(round(2 * half_size / resolution)) + 2
    data = np.full((cells, cells), 100, dtype=np.int8)
    data[1:-1, 1:-1] = 0
    return OccupancyGrid.from_ros(data, resolution, origin)
