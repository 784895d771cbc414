"""Route planning on saved maps: nav2-style costmaps (inflation, keep-out zones) and A*.

.. code-block:: python

    from slamcore.planning import Costmap, Planner
    costmap = Costmap(grid.to_ros(), grid.resolution, grid.origin, keepout=[polygon])
    route = Planner(costmap).plan((1.0, 2.0), (30.0, 8.5))
    route.waypoints, route.length_m, route.eta_s

The package works on plain arrays (ROS occupancy values), so it sits beside ``slamcore.grid``.
"""

from typing import TYPE_CHECKING

from slamcore._lazy import lazy_attributes

if TYPE_CHECKING:
    from slamcore.planning.costmap import (
        INSCRIBED,
        LETHAL,
        NO_INFORMATION,
        Costmap,
        CostmapOptions,
    )
    from slamcore.planning.planner import Planner, PlannerOptions, PlanningError, Route

#: Where each public name lives; imported on first use (PEP 562), because the costmap loads
#: scipy.ndimage (about 25 MB of resident memory with what it pulls in) and the simulator's
#: route kernel, which imports this package's kernels, must not pay for it.
_LAZY = {
    "INSCRIBED": "costmap",
    "LETHAL": "costmap",
    "NO_INFORMATION": "costmap",
    "Costmap": "costmap",
    "CostmapOptions": "costmap",
    "Planner": "planner",
    "PlannerOptions": "planner",
    "PlanningError": "planner",
    "Route": "planner",
}


__getattr__ = lazy_attributes(__name__, _LAZY)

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
