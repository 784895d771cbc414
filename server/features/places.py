"""Places (named stops) and keep-out zones of saved maps, and route planning on those maps.

Places and zones live in SQLite beside the map's index row; every change also rewrites
``places.yaml`` in the map's folder, next to its ROS YAML, so the exported map carries them.
A planner (costmap + A*) is built per map on first use and rebuilt when its zones change.
"""

from __future__ import annotations

import threading
import uuid
from typing import Any

import numpy as np
import yaml

from server.errors import BadInput, Conflict, NotFound, Unprocessable
from server.storage.files import atomic_write_bytes
from server.storage.maps import MapStore
from server.storage.store import Store
from slamcore.planning import Costmap, CostmapOptions, Planner, PlanningError, Route

PLACES_FILE = "places.yaml"
LIVE_PLANNERS = 8  # live sessions whose latest costmap is kept
LIVE_MAP_OPTIONS = CostmapOptions(allow_unknown=True)


class PlaceBook:
    def __init__(self, store: Store, maps: MapStore) -> None:
        self.store = store
        self.maps = maps
        self._lock = threading.RLock()
        self._planners: dict[str, Planner] = {}
        self._live: dict[str, tuple[int, Planner]] = {}  # session id -> (map version, planner)

    # --- places ----------------------------------------------------------------------

    def places(self, map_id: str) -> list[dict[str, Any]]:
        self.maps.get(map_id)
        return self.store.list_places(map_id)

    def place(self, map_id: str, name: str) -> dict[str, Any]:
        for place in self.places(map_id):
            if place["name"] == name:
                return place
        raise NotFound(f"map {map_id} has no place {name!r}", "place")

    def put_place(self, map_id: str, place: dict[str, Any], create: bool) -> dict[str, Any]:
        """Add (``create``: 409 if the name is taken) or replace a place; it must be on the map."""
        meta = self.maps.get(map_id)
        self.check_on_map(meta, place["x"], place["y"], "x")
        with self._lock:
            taken = any(p["name"] == place["name"] for p in self.store.list_places(map_id))
            if create and taken:
                raise Conflict(f"map {map_id} has a place named {place['name']!r}", "name")
            self.store.put_place(map_id, place)
            self._export(meta)
        return place

    def delete_place(self, map_id: str, name: str) -> None:
        meta = self.maps.get(map_id)
        with self._lock:
            if not self.store.delete_place(map_id, name):
                raise NotFound(f"map {map_id} has no place {name!r}", "name")
            self._export(meta)

    # --- zones -----------------------------------------------------------------------

    def zones(self, map_id: str) -> list[dict[str, Any]]:
        self.maps.get(map_id)
        return self.store.list_zones(map_id)

    def add_zone(self, map_id: str, name: str | None, polygon: list) -> dict[str, Any]:
        meta = self.maps.get(map_id)
        for x, y in polygon:
            self.check_on_map(meta, x, y, "polygon")
        zone = {"id": uuid.uuid4().hex[:12], "name": name, "polygon": [list(p) for p in polygon]}
        with self._lock:
            self.store.put_zone(map_id, zone)
            self._planners.pop(map_id, None)
            self._export(meta)
        return zone

    def delete_zone(self, map_id: str, zone_id: str) -> None:
        meta = self.maps.get(map_id)
        with self._lock:
            if not self.store.delete_zone(map_id, zone_id):
                raise NotFound(f"map {map_id} has no zone {zone_id!r}", "zone_id")
            self._planners.pop(map_id, None)
            self._export(meta)

    def export_path(self, map_id: str):
        meta = self.maps.get(map_id)
        path = self.maps.root / meta["id"] / PLACES_FILE
        if not path.exists():
            self._export(meta)
        return path

    def _export(self, meta: dict[str, Any]) -> None:
        document = {
            "map": f"{meta['name']}.yaml",
            "places": self.store.list_places(meta["id"]),
            "keepout_zones": self.store.list_zones(meta["id"]),
        }
        text = yaml.safe_dump(document, sort_keys=False).encode()
        atomic_write_bytes(self.maps.root / meta["id"] / PLACES_FILE, text)

    @staticmethod
    def check_on_map(meta: dict[str, Any], x: float, y: float, field: str) -> None:
        ox, oy = meta["origin"][:2]
        x_max = ox + meta["width"] * meta["resolution"]
        y_max = oy + meta["height"] * meta["resolution"]
        if not (ox <= x < x_max and oy <= y < y_max):
            raise BadInput(
                f"({x:.2f}, {y:.2f}) is off map {meta['id']} "
                f"(x {ox:.2f} .. {x_max:.2f}, y {oy:.2f} .. {y_max:.2f} m)",
                field,
            )

    # --- planning --------------------------------------------------------------------

    def planner(self, map_id: str) -> Planner:
        """The map's planner (blocking: the first call builds the costmap)."""
        with self._lock:
            planner = self._planners.get(map_id)
            if planner is None:
                grid = self.maps.load_grid(map_id)
                polygons = [np.array(z["polygon"]) for z in self.store.list_zones(map_id)]
                costmap = Costmap(grid.to_ros(), grid.resolution, grid.origin, keepout=polygons)
                planner = self._planners[map_id] = Planner(costmap)
            return planner

    def resolve(self, map_id: str, point: dict[str, Any], field: str) -> tuple[float, float]:
        """A start or goal given as ``{"place": name}`` or ``{"x", "y"}`` -> ``(x, y)`` (m)."""
        if point.get("place") is not None:
            try:
                place = self.place(map_id, point["place"])
            except NotFound:
                raise NotFound(
                    f"map {map_id} has no place {point['place']!r}", f"{field}.place"
                ) from None
            return float(place["x"]), float(place["y"])
        if point.get("x") is None or point.get("y") is None:
            raise BadInput(f"{field} needs a place or both x and y", field)
        return float(point["x"]), float(point["y"])

    def plan_live(self, session_id: str, snapshot, start, goal) -> Route:
        """Plan on a live session's map snapshot (ROS cells); the planner of the session's
        latest map version is kept until the map changes."""
        with self._lock:
            version, planner = self._live.pop(session_id, (None, None))
            if planner is None or version != snapshot.version:
                # A map still being built: unknown cells may be driven (nav2's allow_unknown).
                costmap = Costmap(
                    snapshot.cells, snapshot.resolution, snapshot.origin, LIVE_MAP_OPTIONS
                )
                planner = Planner(costmap)
            self._live[session_id] = (snapshot.version, planner)  # the newest last
            while len(self._live) > LIVE_PLANNERS:
                self._live.pop(next(iter(self._live)))
        try:
            return planner.plan(start, goal)
        except PlanningError as exc:
            raise Unprocessable(exc.message, exc.which) from None

    def plan(self, map_id: str, start: tuple[float, float], goal: tuple[float, float]) -> Route:
        """Plan on the saved map; an impossible route is a 422 naming ``start`` or ``goal``."""
        planner = self.planner(map_id)
        try:
            return planner.plan(start, goal)
        except PlanningError as exc:
            raise Unprocessable(exc.message, exc.which) from None
