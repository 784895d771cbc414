"""Procedural floor plans: hospital wings, office floors, ring corridors and atria, with routes.

``generate_world(kind, seed)`` builds a :class:`~slamcore.sim.world.World` that is the same for
the same ``(kind, seed, options)``. ``make_world("gen:KIND:SEED")`` names one
(:func:`parse_generated_name`); ``gen:random:SEED`` picks the kind from the seed.

What varies per seed (lengths in m):

- ``hospital_wing``: one long corridor (``GeneratorOptions.corridor_m``), 1.8 to 3.0 wide,
  patient rooms on both sides with doors every 3.6 to 7.5 m (one spacing per wall), doors
  open, ajar or closed, beds, cabinets and chairs; wall recesses; often a featureless stretch
  (8 to 25 m of plain wall on both sides: the degenerate case for scan matching); sometimes a
  side corridor to a store room, a day room at the east end, and parked carts.
- ``office``: a corridor with offices on the south side and, on the north, offices, meeting
  rooms and an open-plan area (desk clusters, chairs, pillars; 12 to 30 by 8 to 12) that the
  route returns through, so that it closes a loop.
- ``ring``: a rectangular ring corridor (total length ``corridor_m``, at least 48) round a
  core holding a room or two; rooms outside the long sides, plain short sides. The route
  drives the ring twice, so it passes its start twice (a loop closure, then an overlap).
- ``atrium``: an open hall 14 to 28 by 12 to 22 with a grid of pillars, tables and sofas, and
  one or two corridors with rooms leading off it (hall and corridors together
  ``corridor_m`` long, each corridor at least 10); the route laps the hall, then drives each
  corridor to its end and back.

Every route starts and ends at the same point, drives each corridor both ways, and keeps
``ROUTE_CLEARANCE_M`` from walls; furniture that would come closer is left out
(:class:`slamcore.sim.layout.Layout`). People and beam dropouts are simulator options
(``Simulator(people=...)``, ``LidarModel.with_(dropout_probability=...)``); a
:class:`slamcore.sim.scenario.Scenario` bundles them with a generated world.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.sim.floorplan import INTERIOR_WALL_M
from slamcore.sim.layout import Layout
from slamcore.sim.wings import WallSpec, furnish_hall, hall_lap, rooms_along
from slamcore.sim.world import World

GENERATED_KINDS = ("hospital_wing", "office", "ring", "atrium")
#: Prefix of generated world names: ``gen:KIND:SEED``.
GENERATED_PREFIX = "gen"
#: Margin (m) of rock round the building in the grid.
_MARGIN_M = 1.0
#: How far (m) from a corridor's end wall the route turns round.
_END_TURN_M = 1.2


@dataclass(frozen=True)
class GeneratorOptions:
    """Ranges the generator draws from (m). ``room_visits``: rooms the route enters, at most."""

    corridor_m: tuple[float, float] = (20.0, 120.0)  # main corridor (a ring: its whole length)
    corridor_width_m: tuple[float, float] = (1.8, 3.0)
    room_visits: int = 6

    def __post_init__(self) -> None:
        lo, hi = self.corridor_m
        if not 10.0 <= lo <= hi:
            raise ValueError(f"corridor_m must be (lo, hi) with 10 <= lo <= hi, got {lo, hi}")
        lo, hi = self.corridor_width_m
        if not 1.8 <= lo <= hi:
            raise ValueError(f"corridor_width_m must have 1.8 <= lo <= hi, got {lo, hi}")
        if self.room_visits < 0:
            raise ValueError(f"room_visits must be >= 0, got {self.room_visits}")


def generate_world(
    kind: str,
    seed: int,
    options: GeneratorOptions | None = None,
    resolution: float = 0.025,
) -> World:
    """A generated world of ``kind`` (``GENERATED_KINDS`` or ``"random"``) for ``seed``."""
    options = options or GeneratorOptions()
    if kind == "random":
        kind = GENERATED_KINDS[int(np.random.default_rng([seed, 0x6E4]).integers(4))]
    builders = {
        "hospital_wing": _hospital_wing,
        "office": _office,
        "ring": _ring,
        "atrium": _atrium,
    }
    if kind not in builders:
        raise ValueError(f"unknown generated kind {kind!r}: choose {', '.join(GENERATED_KINDS)}")
    rng = np.random.default_rng([seed, GENERATED_KINDS.index(kind)])
    layout, description = builders[kind](rng, options, resolution)
    return layout.finish(f"{GENERATED_PREFIX}:{kind}:{seed}", description)


def parse_generated_name(name: str, default_seed: int = 0) -> tuple[str, int] | None:
    """``(kind, seed)`` of ``gen:KIND[:SEED]``, or None when ``name`` is not a generated one."""
    parts = name.split(":")
    if parts[0] != GENERATED_PREFIX:
        return None
    if len(parts) not in (2, 3) or parts[1] not in (*GENERATED_KINDS, "random"):
        raise ValueError(
            f"generated world names are {GENERATED_PREFIX}:KIND[:SEED] with KIND one of "
            f"{', '.join((*GENERATED_KINDS, 'random'))}; got {name!r}"
        )
    try:
        seed = int(parts[2]) if len(parts) == 3 else default_seed
    except ValueError:
        raise ValueError(f"the seed of {name!r} is not an integer") from None
    return parts[1], seed


def _extent(x0: float, y0: float, x1: float, y1: float) -> tuple[float, float, float, float]:
    return x0 - _MARGIN_M, y0 - _MARGIN_M, x1 + _MARGIN_M, y1 + _MARGIN_M


def _pass(route: list, rooms, y: float, x_from: float, x_to: float) -> None:
    """Drive a corridor's centre line from ``x_from`` to ``x_to``, visiting ``rooms`` on the
    way in the order they come."""
    forward = x_to >= x_from
    for room in sorted(rooms, key=lambda r: r.door_x, reverse=not forward):
        route += room.visit(y)
    route.append((x_to, y))


def _hospital_wing(rng: np.random.Generator, options: GeneratorOptions, resolution: float):
    length = float(rng.uniform(*options.corridor_m))
    width = float(rng.uniform(*options.corridor_width_m))
    spec = WallSpec(style="ward")
    t = INTERIOR_WALL_M
    plain: list[tuple[float, float]] = []
    if rng.random() < 0.7:  # the featureless stretch, on both sides
        span = float(rng.uniform(8.0, max(8.0, min(25.0, 0.5 * length))))
        start = float(rng.uniform(0.1 * length, max(0.1 * length, 0.9 * length - span)))
        plain.append((start, start + span))
    side = None
    if length >= 40.0 and rng.random() < 0.5:
        side_x = float(rng.uniform(0.2 * length, 0.8 * length - 2.5))
        if not any(a - 3.0 < side_x < b + 3.0 for a, b in plain):
            side = (side_x, side_x + width, float(rng.uniform(4.0, 12.0)))
    day_room = float(rng.uniform(8.0, 12.0)) if rng.random() < 0.7 else 0.0
    depth_max = spec.depth[1]
    y_low, y_high = -t - depth_max, width + t + depth_max
    if side is not None:
        y_high += side[2] + 6.0
    layout = Layout(_extent(0.0, y_low, length + day_room, y_high), resolution)
    layout.carve(0.0, 0.0, length, width)
    visits = options.room_visits
    north, north_visits = rooms_along(
        layout, rng, (0.0, length - t), 0.0, width, True, spec,
        plain + ([(side[0], side[1])] if side else []), (visits + 1) // 2,
    )  # fmt: skip
    south, south_visits = rooms_along(
        layout, rng, (0.0, length - t), 0.0, width, False, spec, plain, visits // 2
    )
    y = width / 2.0
    start = (_END_TURN_M + 0.3, y)
    route = [start]
    side_visit = _side_corridor(layout, side, width, width + 2 * t + depth_max) if side else []
    if day_room:
        hall = (length, -t - spec.depth[0], length + day_room, width + t + spec.depth[0])
        layout.carve(*hall)
        furnish_hall(layout, rng, hall, None)
    # Out along the corridor (north rooms, the side corridor), back along it (south rooms).
    for room in sorted(north_visits, key=lambda r: r.door_x):
        if side_visit and side_visit[0][0] < room.door_x:
            route += side_visit
            side_visit = []
        route += room.visit(y)
    route += side_visit
    if day_room:
        route += [(length + 0.5, y), *hall_lap(*hall, y, west=True), (length + 0.5, y)]
    else:
        route.append((length - _END_TURN_M, y))
    _pass(route, south_visits, y, route[-1][0], start[0])
    if rng.random() < 0.6 and width >= 2.4:  # carts parked against the corridor walls
        for _ in range(int(rng.integers(1, 4))):
            cx = float(rng.uniform(2.0, length - 3.0))
            cy = 0.0 if rng.random() < 0.5 else width - 0.6
            layout.furniture_box(cx, cy, cx + 1.2, cy + 0.6)
    layout.route = route
    n_rooms = len(north) + len(south)
    return layout, (
        f"generated hospital wing: {length:.0f} m x {width:.1f} m corridor, {n_rooms} rooms"
        + (", a featureless stretch" if plain else "")
        + (", a side corridor" if side else "")
        + (", a day room" if day_room else "")
    )


def _side_corridor(layout: Layout, side, width: float, beyond_rooms: float) -> list:
    """Carve a side corridor north from the main one, past the rooms, to a store room with
    shelving; return the route's visit to the store and back. ``side`` is (x0, x1, extra):
    the corridor's west and east walls and how far (m) it reaches past ``beyond_rooms`` (y)."""
    x0, x1, extra = side
    top = beyond_rooms + extra
    layout.carve(x0, width - 0.01, x1, top)
    store = (x0 - 2.0, top, x1 + 2.0, top + 5.0)
    layout.carve(*store)
    for shelf_x in (store[0] + 0.1, store[2] - 0.6):
        layout.furniture_box(shelf_x, store[1] + 0.5, shelf_x + 0.5, store[3] - 0.1)
    centre, y = 0.5 * (x0 + x1), 0.5 * width
    return [(centre, y), (centre, top + 2.5), (centre, y)]


def _office(rng: np.random.Generator, options: GeneratorOptions, resolution: float):
    length = float(rng.uniform(*options.corridor_m))
    lo, hi = options.corridor_width_m
    width = float(rng.uniform(lo, max(lo, min(hi, 2.4))))
    t = INTERIOR_WALL_M
    offices = WallSpec(spacing=(3.2, 5.0), depth=(4.5, 6.0), style="office", p_closed=0.5)
    rooms = WallSpec(spacing=(3.5, 8.0), depth=(5.0, 6.0), style="office", p_closed=0.3)
    plan_depth = float(rng.uniform(8.0, 12.0))
    span = float(rng.uniform(min(12.0, 0.6 * length), min(30.0, 0.6 * length)))
    xa = float(rng.uniform(0.1 * length, 0.9 * length - span))
    xb = xa + span
    y_top = width + max(plan_depth, t + rooms.depth[1])
    layout = Layout(_extent(0.0, -t - offices.depth[1], length, y_top), resolution)
    layout.carve(0.0, 0.0, length, width)
    visits = options.room_visits
    south, south_visits = rooms_along(
        layout, rng, (0.0, length - t), 0.0, width, False, offices, (), (visits + 1) // 2
    )
    north, north_visits = rooms_along(
        layout, rng, (0.0, length - t), 0.0, width, True, rooms, [(xa - t, xb + t)], visits // 2
    )
    # The open-plan area: no wall to the corridor, desk clusters either side of a lane.
    layout.carve(xa, width - 0.01, xb, width + plan_depth)
    lane = width + 0.5 * plan_depth
    for x0 in np.arange(xa + 1.0, xb - 4.0, 4.6):
        for y0 in (lane - 1.3 - 1.6, lane + 1.3):
            if y0 < width + 0.6 or y0 + 1.6 > width + plan_depth - 0.6:
                continue
            layout.furniture_box(x0, y0, x0 + 3.2, y0 + 1.6)
            for cx in (x0 + 0.8, x0 + 2.4):
                for cy in (y0 - 0.5, y0 + 2.1):
                    if rng.random() < 0.8:
                        layout.furniture_disc(cx + float(rng.uniform(-0.15, 0.15)), cy, 0.25)
    for px in np.arange(xa + 3.0, xb - 1.0, float(rng.uniform(5.0, 7.0))):
        layout.furniture_box(px - 0.2, width + 0.1, px + 0.2, width + 0.5)  # structural pillars
        layout.furniture_box(px - 0.2, width + plan_depth - 1.6, px + 0.2, width + plan_depth - 1.2)
    # Out along the corridor (south offices), back (north rooms) with the open plan on the way.
    y = width / 2.0
    start = (_END_TURN_M + 0.3, y)
    route = [start]
    _pass(route, south_visits, y, start[0], length - _END_TURN_M)
    _pass(route, [r for r in north_visits if r.door_x > xb], y, route[-1][0], xb - 1.5)
    route += [(xb - 1.5, lane), (xa + 1.5, lane), (xa + 1.5, y)]
    _pass(route, [r for r in north_visits if r.door_x < xa], y, xa + 1.5, start[0])
    layout.route = route
    return layout, (
        f"generated office floor: {length:.0f} m x {width:.1f} m corridor, "
        f"{len(south) + len(north)} rooms, a {span:.0f} m x {plan_depth:.0f} m open-plan area"
    )


def _ring(rng: np.random.Generator, options: GeneratorOptions, resolution: float):
    lo, hi = options.corridor_m
    perimeter = float(rng.uniform(max(lo, 48.0), max(hi, 48.0)))
    width = float(rng.uniform(*options.corridor_width_m))
    aspect = float(rng.uniform(1.0, 2.0))
    a = 0.5 * perimeter * aspect / (1.0 + aspect)  # centre-line sides (m) along x and y
    b = 0.5 * perimeter - a
    h, t = 0.5 * width, INTERIOR_WALL_M
    spec = WallSpec(style=str(rng.choice(["ward", "office"])), alcove_probability=0.15)
    reach = h + t + spec.depth[1]
    layout = Layout(_extent(-reach, -reach, a + reach, b + reach), resolution)
    layout.carve(-h, -h, a + h, h)
    layout.carve(-h, b - h, a + h, b + h)
    layout.carve(-h, -h, h, b + h)
    layout.carve(a - h, -h, a + h, b + h)
    visits = options.room_visits
    plain = []
    if rng.random() < 0.5:  # a featureless stretch on the south side
        span = float(rng.uniform(0.3, 0.6)) * a
        plain.append((0.5 * (a - span), 0.5 * (a + span)))
    south, south_visits = rooms_along(
        layout, rng, (-h, a + h), -h, width, False, spec, plain, visits // 3
    )
    north, north_visits = rooms_along(
        layout, rng, (-h, a + h), b - h, width, True, spec, (), visits // 3
    )
    # A room or two in the core, off the south side; the rest of the core is solid.
    core_height = b - width - 2 * t
    core_spec = WallSpec(
        spacing=(4.0, 6.0), depth=(min(4.0, core_height - 1.0), min(5.0, core_height - 1.0)),
        alcove_probability=0.0, style="store",
    )  # fmt: skip
    core_x = float(rng.uniform(h + t, max(h + t, a - h - t - 12.0)))
    core, core_visits = rooms_along(
        layout, rng, (core_x, min(core_x + 12.0, a - h - t)), -h, width, True, core_spec, (),
        visits - 2 * (visits // 3),
    )  # fmt: skip
    # Two laps counter-clockwise from the middle of the south side: the second closes the loop
    # and drives the whole ring again (the overlap).
    start = (0.5 * a, 0.0)
    route = [start]
    south_side = south_visits + core_visits
    _pass(route, [r for r in south_side if r.door_x > start[0]], 0.0, start[0], a)
    route.append((a, b))
    _pass(route, north_visits, b, a, 0.0)
    route.append((0.0, 0.0))
    _pass(route, [r for r in south_side if r.door_x <= start[0]], 0.0, 0.0, start[0])
    route += [(a, 0.0), (a, b), (0.0, b), (0.0, 0.0), start]
    layout.route = route
    return layout, (
        f"generated ring: {a:.0f} m x {b:.0f} m ring corridor {width:.1f} m wide "
        f"({perimeter:.0f} m round), {len(south) + len(north) + len(core)} rooms"
    )


def _atrium(rng: np.random.Generator, options: GeneratorOptions, resolution: float):
    hall_w = float(rng.uniform(14.0, 28.0))
    hall_h = float(rng.uniform(12.0, 22.0))
    width = float(rng.uniform(*options.corridor_width_m))
    total = float(rng.uniform(*options.corridor_m)) - hall_w  # the hall is part of the way
    west = total >= 30.0 and rng.random() < 0.5
    east_length = max(10.0, 0.6 * total if west else total)
    west_length = max(10.0, 0.4 * total) if west else 0.0
    spec = WallSpec(style=str(rng.choice(["ward", "office"])))
    t = INTERIOR_WALL_M
    y = 0.5 * hall_h
    y0 = y - 0.5 * width
    reach = 0.5 * width + t + spec.depth[1]
    extent = (-west_length, min(0.0, y - reach), hall_w + east_length, max(hall_h, y + reach))
    layout = Layout(_extent(*extent), resolution)
    hall = (0.0, 0.0, hall_w, hall_h)
    layout.carve(*hall)
    furnish_hall(layout, rng, hall, float(rng.uniform(5.0, 7.0)))
    visits = options.room_visits
    corridors = [(hall_w, hall_w + east_length)]
    if west:
        corridors.append((-west_length, 0.0))
    start = (hall[0] + 1.8, y)
    route = hall_lap(*hall, y, west=True)
    for index, (xa, xb) in enumerate(corridors):
        layout.carve(xa - 0.01, y0, xb + 0.01, y0 + width)
        share = visits // len(corridors) + (index < visits % len(corridors))
        x_range = (xa + t, xb - t)
        _, north_visits = rooms_along(layout, rng, x_range, y0, width, True, spec, (), share // 2)
        _, south_visits = rooms_along(
            layout, rng, x_range, y0, width, False, spec, (), share - share // 2
        )
        far = xb - _END_TURN_M if index == 0 else xa + _END_TURN_M
        _pass(route, north_visits, y, start[0], far)
        _pass(route, south_visits, y, far, start[0])
    layout.route = route
    return layout, (
        f"generated atrium: {hall_w:.0f} m x {hall_h:.0f} m hall with pillars, "
        f"{len(corridors)} corridor(s) {width:.1f} m wide, {east_length + west_length:.0f} m long"
    )
