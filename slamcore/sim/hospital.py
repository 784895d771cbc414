"""The ``hospital`` world: one ward floor of a hospital, and a delivery robot's round through it.

Layout (x east, y north, metres; the building's inner faces span 54 m x 15 m):

- a 2.4 m wide corridor along x at y = 6.3 .. 8.7;
- patient rooms 4 m wide and 6.15 m deep on both sides, each with a 1.2 m door (open, ajar or
  closed), an en-suite bathroom beside the door, one or two beds with their heads at the
  window wall, bedside cabinets and a chair;
- a nurses' station in an open bay on the north side (x = 20 .. 28): a U-shaped counter with
  chairs, and a medication room and a staff room behind it;
- a utility room with shelving, a stairwell and a linen store at the west end (doors closed);
- a day room at the east end with tables, chairs, a sofa and plants;
- a linen cart and a wheelchair parked in the corridor.

The route starts at the nurses' station, drives west visiting patient rooms (into the room, a
look around, back out), turns at the west end, drives east visiting more rooms and a lap of the
day room, and ends back at the station, so that a SLAM run closes a loop.
"""

from __future__ import annotations

import numpy as np

from slamcore.sim.floorplan import EXTERIOR_WALL_M, INTERIOR_WALL_M, FloorPlan

LENGTH_M = 54.0
DEPTH_M = 15.0
CORRIDOR_SOUTH_Y = 6.3
CORRIDOR_NORTH_Y = 8.7
CORRIDOR_CENTRE_Y = 0.5 * (CORRIDOR_SOUTH_Y + CORRIDOR_NORTH_Y)
ROOM_WIDTH_M = 4.0
ROOM_DOOR_HINGE_U = 0.35
ROOM_DOOR_WIDTH_M = 1.2
STATION_X = (20.0, 28.0)
DAY_ROOM_X = 48.0

# Rooms (x of their west partition) that the route visits; their doors are always open.
_VISITED_NORTH = (16.0, 8.0, 36.0)
_VISITED_SOUTH = (12.0, 4.0, 24.0, 32.0, 44.0)
_NORTH_ROOMS = (4.0, 8.0, 12.0, 16.0, 28.0, 32.0, 36.0, 40.0, 44.0)
_SOUTH_ROOMS = (4.0, 8.0, 12.0, 16.0, 24.0, 28.0, 32.0, 36.0, 40.0, 44.0)


class _Side:
    """Local room coordinates: ``u`` along the corridor from the west partition, ``w`` depth
    into the room from the room-side face of the corridor wall."""

    def __init__(self, plan: FloorPlan, x0: float, north: bool) -> None:
        self.plan = plan
        self.x0 = x0
        self.sign = 1.0 if north else -1.0
        half = INTERIOR_WALL_M / 2.0
        self.wall_centre_y = CORRIDOR_NORTH_Y + half if north else CORRIDOR_SOUTH_Y - half
        self.face_y = CORRIDOR_NORTH_Y + 2 * half if north else CORRIDOR_SOUTH_Y - 2 * half

    def xy(self, u: float, w: float) -> tuple[float, float]:
        return self.x0 + u, self.face_y + self.sign * w

    def box(self, u0: float, w0: float, u1: float, w1: float) -> None:
        (x0, y0), (x1, y1) = self.xy(u0, w0), self.xy(u1, w1)
        self.plan.box(x0, y0, x1, y1)

    def wall(self, u0: float, w0: float, u1: float, w1: float) -> None:
        (x0, y0), (x1, y1) = self.xy(u0, w0), self.xy(u1, w1)
        self.plan.segment(x0, y0, x1, y1, INTERIOR_WALL_M)

    def corridor_door(self, hinge_u: float, width: float, opening_deg: float) -> None:
        self.plan.door(
            (self.x0 + hinge_u, self.wall_centre_y),
            (1.0, 0.0),
            (0.0, self.sign),
            width,
            INTERIOR_WALL_M,
            opening_deg,
        )


def _door_angle(rng: np.random.Generator, visited: bool) -> float:
    if visited:
        return 90.0
    state = rng.choice(3, p=[0.45, 0.2, 0.35])  # closed, ajar, open
    return (0.0, float(rng.uniform(20.0, 45.0)), 90.0)[state]


def _patient_room(plan: FloorPlan, x0: float, north: bool, visited: bool, rng) -> None:
    side = _Side(plan, x0, north)
    side.corridor_door(ROOM_DOOR_HINGE_U, ROOM_DOOR_WIDTH_M, _door_angle(rng, visited))
    # En-suite bathroom beside the door; its door swings into the bathroom.
    side.wall(2.0, 0.0, 2.0, 2.3)
    side.wall(2.0, 2.3, ROOM_WIDTH_M, 2.3)
    bathroom_door = 0.0 if rng.random() < 0.5 else 80.0
    hinge_x, hinge_y = side.xy(2.35, 2.3)
    plan.door(
        (hinge_x, hinge_y), (1.0, 0.0), (0.0, -side.sign), 0.85, INTERIOR_WALL_M, bathroom_door
    )
    # Beds: heads at the window wall (w = 6.15), 0.95 m x 2.1 m, with bedside cabinets.
    depth = CORRIDOR_SOUTH_Y - INTERIOR_WALL_M if not north else DEPTH_M - side.face_y
    bed_centres = (1.05, 3.05) if rng.random() < 0.6 else (2.2,)
    for centre in bed_centres:
        side.box(centre - 0.475, depth - 2.2, centre + 0.475, depth - 0.1)
        cabinet_u = centre + 0.55 if centre + 1.05 < ROOM_WIDTH_M else centre - 1.0
        side.box(cabinet_u, depth - 0.55, cabinet_u + 0.45, depth - 0.1)
    if len(bed_centres) == 1:
        side.box(3.25, 3.0, 3.75, 3.5)  # visitor chair
        side.box(0.2, depth - 1.0, 0.8, depth - 0.2)  # wardrobe by the window
    else:
        side.box(ROOM_WIDTH_M - 0.7, 2.6, ROOM_WIDTH_M - 0.2, 3.1)  # chair beside the bath


def _room_visit(x0: float, north: bool) -> list[tuple[float, float]]:
    """Waypoints from the corridor into a patient room, a look around, and back out."""
    sign = 1.0 if north else -1.0
    face = CORRIDOR_NORTH_Y + INTERIOR_WALL_M if north else CORRIDOR_SOUTH_Y - INTERIOR_WALL_M
    door_x = x0 + ROOM_DOOR_HINGE_U + ROOM_DOOR_WIDTH_M / 2.0
    inside_y = face + sign * 3.1
    return [
        (door_x, CORRIDOR_CENTRE_Y),
        (door_x, inside_y),
        (x0 + 2.2, inside_y),
        (door_x, inside_y),
        (door_x, CORRIDOR_CENTRE_Y),
    ]


def _nurses_station(plan: FloorPlan) -> None:
    x0, x1 = STATION_X
    # The bay has no corridor wall: cut it out between the partitions.
    plan.box(x0 + 0.075, CORRIDOR_NORTH_Y - 0.01, x1 - 0.075, CORRIDOR_NORTH_Y + 0.2, False)
    back_y = 12.6
    plan.segment(x0, back_y, x1, back_y, INTERIOR_WALL_M)
    plan.segment(24.0, back_y, 24.0, DEPTH_M, INTERIOR_WALL_M)
    plan.door((20.8, back_y), (1.0, 0.0), (0.0, 1.0), 0.9, INTERIOR_WALL_M, 0.0)  # medication
    plan.door((25.9, back_y), (1.0, 0.0), (0.0, 1.0), 0.9, INTERIOR_WALL_M, 35.0)  # staff room
    # U-shaped counter, open towards the back rooms, with three chairs behind it.
    plan.box(21.2, 10.0, 26.8, 10.6)
    plan.box(21.2, 10.6, 21.8, 11.9)
    plan.box(26.2, 10.6, 26.8, 11.9)
    for chair_x in (22.7, 24.0, 25.3):
        plan.disc(chair_x, 11.3, 0.25)
    plan.box(20.1, 12.0, 20.9, 12.45)  # printer cabinet against the back wall
    plan.box(27.2, 12.0, 27.9, 12.45)  # notes trolley


def _utility_room(plan: FloorPlan, x0: float) -> None:
    side = _Side(plan, x0, north=False)
    side.corridor_door(ROOM_DOOR_HINGE_U, 1.0, 0.0)
    side.box(0.2, 1.5, 0.7, 5.9)  # shelving along the walls
    side.box(3.3, 1.5, 3.8, 5.9)
    side.box(1.0, 5.4, 3.0, 5.9)


def _day_room(plan: FloorPlan) -> None:
    for cx, cy in ((50.4, 4.0), (51.6, 11.2)):
        plan.disc(cx, cy, 0.5)  # round table
        for angle in np.linspace(0.0, 2.0 * np.pi, 4, endpoint=False) + np.pi / 4:
            plan.disc(cx + 0.85 * np.cos(angle), cy + 0.85 * np.sin(angle), 0.22)  # chairs
    plan.box(53.0, 9.0, 53.9, 11.4)  # sofa against the east wall
    plan.box(53.3, 3.0, 53.9, 5.0)  # television cabinet
    plan.box(49.0, 13.6, 49.8, 14.4)  # armchairs
    plan.box(50.3, 13.6, 51.1, 14.4)
    for cx, cy in ((48.6, 0.6), (53.4, 14.4), (53.4, 0.6)):
        plan.disc(cx, cy, 0.3)  # plant pots


def _route() -> np.ndarray:
    y = CORRIDOR_CENTRE_Y
    points: list[tuple[float, float]] = [(24.0, 9.3), (24.0, y)]
    west = sorted(
        [(x, True) for x in _VISITED_NORTH if x < STATION_X[0]]
        + [(x, False) for x in _VISITED_SOUTH if x < STATION_X[0]],
        reverse=True,
    )
    for x0, north in west:
        points += _room_visit(x0, north)
    points += [(1.6, y)]
    east = sorted(
        [(x, True) for x in _VISITED_NORTH if x >= STATION_X[0]]
        + [(x, False) for x in _VISITED_SOUTH if x >= STATION_X[0]]
    )
    for x0, north in east:
        points += _room_visit(x0, north)
    # A lap of the day room around its southern table, then back to the station.
    points += [
        (49.8, y),
        (51.2, 6.2),
        (52.2, 4.0),
        (51.3, 2.2),
        (48.9, 2.4),
        (48.9, 5.6),
        (49.8, y),
        (24.0, y),
        (24.0, 9.3),
    ]
    return np.array(points, dtype=np.float64)


def build_hospital(resolution: float, seed: int):
    """Return ``(occupied, origin, route, start_heading)`` of the ward for a seed."""
    rng = np.random.default_rng(seed)
    margin = 1.0
    plan = FloorPlan(LENGTH_M + 2 * margin, DEPTH_M + 2 * margin, resolution, (-margin, -margin))
    plan.outline(0.0, 0.0, LENGTH_M, DEPTH_M, EXTERIOR_WALL_M)
    half = INTERIOR_WALL_M / 2.0
    # Corridor walls up to the day room; partitions between rooms.
    for wall_y in (CORRIDOR_SOUTH_Y - half, CORRIDOR_NORTH_Y + half):
        plan.segment(0.0, wall_y, DAY_ROOM_X, wall_y, INTERIOR_WALL_M)
    for x in np.arange(ROOM_WIDTH_M, DAY_ROOM_X + 0.1, ROOM_WIDTH_M):
        plan.segment(x, 0.0, x, CORRIDOR_SOUTH_Y, INTERIOR_WALL_M)
        if not STATION_X[0] < x < STATION_X[1]:  # the station bay has its own walls
            plan.segment(x, CORRIDOR_NORTH_Y, x, DEPTH_M, INTERIOR_WALL_M)
    # West end: stairwell (south) and linen store (north), doors closed.
    _Side(plan, 0.0, north=False).corridor_door(0.8, 1.4, 0.0)
    _Side(plan, 0.0, north=True).corridor_door(1.2, 1.0, 0.0)
    for x0 in _NORTH_ROOMS:
        _patient_room(plan, x0, True, x0 in _VISITED_NORTH, rng)
    for x0 in _SOUTH_ROOMS:
        _patient_room(plan, x0, False, x0 in _VISITED_SOUTH, rng)
    _utility_room(plan, 20.0)
    _nurses_station(plan)
    _day_room(plan)
    # Parked in the corridor: a linen cart (south wall) and a wheelchair (north wall).
    cart_x = 13.8 + float(rng.uniform(-0.3, 0.3))
    plan.box(cart_x, CORRIDOR_SOUTH_Y, cart_x + 1.2, CORRIDOR_SOUTH_Y + 0.6)
    chair_x = 39.0 + float(rng.uniform(-0.3, 0.3))
    plan.box(chair_x, CORRIDOR_NORTH_Y - 0.65, chair_x + 0.65, CORRIDOR_NORTH_Y)
    return plan.occupied, plan.origin, _route(), -np.pi / 2


def hospital_places() -> list[dict]:
    """Named stops of the ward (m, rad): the stations a delivery robot serves.

    Each is ``{"name", "kind", "x", "y", "theta"}``: the nurses' station, a pharmacy hatch
    beside the medication room, a charger at the west end of the corridor, the day room and the
    patient rooms whose doors are always open (a stop inside each, by the door).
    """
    y = CORRIDOR_CENTRE_Y
    places = [
        {"name": "nurse-station", "kind": "nurse_station", "x": 24.0, "y": 9.3, "theta": 1.5708},
        {"name": "pharmacy", "kind": "pharmacy", "x": 20.9, "y": 9.2, "theta": 1.5708},
        {"name": "charger", "kind": "charger", "x": 1.6, "y": y, "theta": 3.1416},
        {"name": "day-room", "kind": "room", "x": 50.6, "y": 7.0, "theta": 0.0},
    ]
    for north, rooms in ((True, _VISITED_NORTH), (False, _VISITED_SOUTH)):
        for x0 in sorted(rooms):
            door_x, inside_y = _room_visit(x0, north)[1]
            wing = "N" if north else "S"
            places.append(
                {"name": f"room-{wing}{int(x0):02d}", "kind": "room", "x": door_x,
                 "y": round(inside_y, 3), "theta": 1.5708 if north else -1.5708}
            )  # fmt: skip
    return places
