"""Route planning on saved maps: nav2-style costmaps (inflation, keep-out zones) and A*.

.. code-block:: python

    from slamcore.planning import Costmap, Planner
    costmap = Costmap(grid.to_ros(), grid.resolution, grid.origin, keepout=[polygon])
    route = Planner(costmap).plan((1.0, 2.0), (30.0, 8.5))
    route.waypoints, route.length_m, route.eta_s

The package works on plain arrays (ROS occupancy values), so it sits beside ``slamcore.grid``.
"""

from slamcore.planning.costmap import (
    INSCRIBED,
    LETHAL,
    NO_INFORMATION,
    Costmap,
    CostmapOptions,
)
from slamcore.planning.planner import Planner, PlannerOptions, PlanningError, Route

__all__ = [
    "INSCRIBED",
    "LETHAL",
    "NO_INFORMATION",
    "Costmap",
    "CostmapOptions",
    "Planner",
    "PlannerOptions",
    "PlanningError",
    "Route",
]
