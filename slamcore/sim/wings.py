"""Parts of generated floor plans: rooms along a corridor, their furniture, open halls.

Corridors run along x. A corridor's band is ``y0 .. y0 + width``; rooms on its north side start
one partition (``INTERIOR_WALL_M``) above it, rooms on its south side end one partition below
it. Each room has a door near its west partition; the leaf swings into the room. The route
visits a room by driving from the corridor's centre line through the door's middle, then
sideways to the room's middle, and back out the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.sim.floorplan import INTERIOR_WALL_M
from slamcore.sim.layout import Layout, door_angle

#: Distance (m) of a door's hinge from the room's west partition.
DOOR_HINGE_OFFSET_M = 0.35
#: Width (m) of doors the route drives through; other doors are 0.9 m up to this.
VISITED_DOOR_M = 1.2
#: How far (m) into a room the route turns towards the room's middle: past an open leaf.
ROOM_INSIDE_M = 2.1
#: Space (m) between the route and the walls of an open hall it laps.
HALL_LAP_INSET_M = 1.8


@dataclass(frozen=True)
class WallSpec:
    """What lines one side of a corridor. Lengths in m, probabilities in [0, 1]."""

    spacing: tuple[float, float] = (3.6, 7.5)  # door to door, uniform per wall
    depth: tuple[float, float] = (5.0, 6.5)  # rooms, uniform per wall
    alcove_probability: float = 0.1  # per slot: a recess instead of a room
    p_closed: float = 0.4  # of a door the route does not drive through
    style: str = "ward"  # room furniture: "ward", "office" or "store"


@dataclass(frozen=True)
class Room:
    """A room beside a corridor (m): west and east partition faces, depth, door hinge x."""

    x0: float
    x1: float
    north: bool
    face_y: float  # the room's face of the corridor wall
    depth: float
    door_x: float
    door_width: float

    @property
    def sign(self) -> float:
        return 1.0 if self.north else -1.0

    def visit(self, corridor_y: float) -> list[tuple[float, float]]:
        """Waypoints from the corridor's centre line into the room, a look round, and out."""
        door_centre = self.door_x + 0.5 * self.door_width
        inside = self.face_y + self.sign * min(ROOM_INSIDE_M, 0.5 * self.depth)
        middle = 0.5 * (self.x0 + self.x1)
        points = [(door_centre, corridor_y), (door_centre, inside)]
        if middle - door_centre > 0.5:
            points += [(middle, inside), (door_centre, inside)]
        return [*points, (door_centre, corridor_y)]


def rooms_along(
    layout: Layout,
    rng: np.random.Generator,
    x_range: tuple[float, float],
    y0: float,
    width: float,
    north: bool,
    spec: WallSpec,
    keep_plain: list[tuple[float, float]] = (),
    visits: int = 0,
) -> tuple[list[Room], list[Room]]:
    """Carve rooms (and alcoves) along one side of a corridor; return ``(rooms, visited)``.

    Rooms fill ``x_range`` (m) except the spans in ``keep_plain``, which stay plain wall (a
    featureless stretch, or room for a side corridor). ``visits`` rooms, picked at random, get
    wide-open doors for the route.
    """
    t = INTERIOR_WALL_M
    sign = 1.0 if north else -1.0
    face_y = y0 + width + t if north else y0 - t
    wall_y = face_y - sign * t / 2.0
    spacing = float(rng.uniform(*spec.spacing))
    depth = float(rng.uniform(*spec.depth))
    slots: list[tuple[float, float]] = []
    x, x_end = x_range
    while x < x_end:
        room_width = spacing * float(rng.uniform(0.9, 1.1)) - t
        # A room and its partitions may not overlap a plain span (1e-9: rounding of x - t).
        blocked = [b for a, b in keep_plain if a < x + room_width + t and x - t < b - 1e-9]
        if blocked:
            x = max(blocked) + t
            continue
        if x + room_width > x_end:
            break
        if rng.random() < spec.alcove_probability:
            # A recess in the corridor wall (a niche for a cart), plain wall on either side.
            length = float(rng.uniform(1.0, max(room_width - 1.0, 1.0)))
            recess = float(rng.uniform(0.3, 0.8))
            layout.carve(x + 0.5, face_y - sign * t, x + 0.5 + length, face_y + sign * (recess - t))
            x += room_width + t
            continue
        slots.append((x, x + room_width))
        x += room_width + t
    chosen = set(rng.permutation(len(slots))[: min(visits, len(slots))].tolist())
    rooms, visited = [], []
    for index, (a, b) in enumerate(slots):
        is_visited = index in chosen
        door_width = VISITED_DOOR_M if is_visited else float(rng.uniform(0.9, VISITED_DOOR_M))
        door_width = min(door_width, b - a - DOOR_HINGE_OFFSET_M - 0.2)
        room = Room(a, b, north, face_y, depth, a + DOOR_HINGE_OFFSET_M, door_width)
        y_far = face_y + sign * depth
        layout.carve(a, face_y, b, y_far)
        layout.door(
            (room.door_x, wall_y), (1.0, 0.0), (0.0, sign), door_width, t,
            door_angle(rng, is_visited, spec.p_closed),
        )  # fmt: skip
        furnish_room(layout, rng, room, spec.style)
        rooms.append(room)
        if is_visited:
            visited.append(room)
    return rooms, visited


def furnish_room(layout: Layout, rng: np.random.Generator, room: Room, style: str) -> None:
    """Furniture against a room's far and side walls (beds, desks, shelves)."""
    s, far = room.sign, room.face_y + room.sign * room.depth

    def box(u0: float, w0: float, u1: float, w1: float) -> None:
        # u along the corridor from the west partition, w depth from the corridor wall.
        layout.furniture_box(room.x0 + u0, room.face_y + s * w0, room.x0 + u1, room.face_y + s * w1)

    width, depth = room.x1 - room.x0, room.depth
    if style == "ward":
        beds = (0.3 * width, 0.75 * width) if width > 4.5 and rng.random() < 0.7 else (width / 2,)
        for centre in beds:
            box(centre - 0.475, depth - 2.2, centre + 0.475, depth - 0.1)  # bed, head to window
            box(centre + 0.55, depth - 0.55, centre + 1.0, depth - 0.1)  # bedside cabinet
        box(width - 0.6, 0.2, width - 0.1, 1.4)  # wardrobe beside the door
        layout.furniture_disc(room.x0 + width - 0.5, far - s * 2.8, 0.25)  # visitor chair
    elif style == "office":
        desk_u = float(rng.uniform(0.3, max(width - 2.0, 0.3)))
        box(desk_u, depth - 0.8, desk_u + 1.6, depth - 0.1)  # desk at the window
        layout.furniture_disc(room.x0 + desk_u + 0.8, far - s * 1.3, 0.25)  # chair
        box(width - 0.5, depth - 2.5, width - 0.1, depth - 1.2)  # cabinet
    else:  # store: shelving along both side walls and the far wall
        box(0.1, 1.5, 0.6, depth - 0.2)
        box(width - 0.6, 1.5, width - 0.1, depth - 0.2)
        box(1.0, depth - 0.6, width - 1.0, depth - 0.1)


def hall_lap(x0: float, y0: float, x1: float, y1: float, entry_y: float, west: bool):
    """A lap round an open hall (m), ``HALL_LAP_INSET_M`` inside its walls, from and back to
    the point on its west (or east) lap side at height ``entry_y``."""
    i = HALL_LAP_INSET_M
    if west:
        corners = [(x0 + i, y0 + i), (x1 - i, y0 + i), (x1 - i, y1 - i), (x0 + i, y1 - i)]
        side_x = x0 + i
    else:
        corners = [(x1 - i, y1 - i), (x0 + i, y1 - i), (x0 + i, y0 + i), (x1 - i, y0 + i)]
        side_x = x1 - i
    return [(side_x, entry_y), *corners, (side_x, entry_y)]


def furnish_hall(layout: Layout, rng: np.random.Generator, box, pillar_spacing: float | None):
    """Tables with chairs, sofas and plants in an open hall ``box`` (m); optionally a grid of
    pillars ``pillar_spacing`` (m) apart that leaves the hall's two centre lines free."""
    x0, y0, x1, y1 = box
    cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    if pillar_spacing:
        half = pillar_spacing / 2.0
        xs = np.concatenate((np.arange(cx + half, x1 - 3.0, pillar_spacing),
                             np.arange(cx - half, x0 + 3.0, -pillar_spacing)))  # fmt: skip
        ys = np.concatenate((np.arange(cy + half, y1 - 3.0, pillar_spacing),
                             np.arange(cy - half, y0 + 3.0, -pillar_spacing)))  # fmt: skip
        square = rng.random() < 0.5
        radius = float(rng.uniform(0.2, 0.4))
        for px in xs:
            for py in ys:
                if square:
                    layout.furniture_box(px - radius, py - radius, px + radius, py + radius)
                else:
                    layout.furniture_disc(float(px), float(py), radius)
    tables: list[tuple[float, float]] = []
    for _ in range(int(rng.integers(2, 5))):  # round tables with four chairs, not overlapping
        tx = float(rng.uniform(x0 + 3.5, x1 - 3.5))
        ty = float(rng.uniform(y0 + 3.5, y1 - 3.5))
        if any(np.hypot(tx - ox, ty - oy) < 2.6 for ox, oy in tables):
            continue
        tables.append((tx, ty))
        layout.furniture_disc(tx, ty, 0.5)
        for angle in np.linspace(0.0, 2.0 * np.pi, 4, endpoint=False) + np.pi / 4:
            layout.furniture_disc(tx + 0.85 * np.cos(angle), ty + 0.85 * np.sin(angle), 0.22)
    for _ in range(int(rng.integers(1, 4))):  # sofas and benches against the walls
        length = float(rng.uniform(1.5, 2.5))
        if rng.random() < 0.5:
            bx = float(rng.uniform(x0 + 0.5, x1 - 0.5 - length))
            by = y0 + 0.05 if rng.random() < 0.5 else y1 - 0.85
            layout.furniture_box(bx, by, bx + length, by + 0.8)
        else:
            by = float(rng.uniform(y0 + 0.5, y1 - 0.5 - length))
            bx = x0 + 0.05 if rng.random() < 0.5 else x1 - 0.85
            layout.furniture_box(bx, by, bx + 0.8, by + length)
    for px, py in ((x0 + 0.5, y0 + 0.5), (x1 - 0.5, y1 - 0.5), (x0 + 0.5, y1 - 0.5)):
        layout.furniture_disc(px, py, 0.3)  # plant pots in the corners
