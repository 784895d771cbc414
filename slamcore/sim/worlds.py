"""Built-in worlds: ``hospital``, ``corridor``, ``loop`` and ``office``; generated ones.

``make_world("gen:KIND:SEED")`` builds a procedurally generated world
(:mod:`slamcore.sim.generator`): KIND is ``hospital_wing``, ``office``, ``ring``, ``atrium`` or
``random``; without ``:SEED`` the ``seed`` argument is used.

Built-in worlds are drawn at ``DEFAULT_RESOLUTION_M`` (0.025 m), finer than the 0.05 m SLAM
grid, so that simulated ranges are not quantised to the map's cells. The space outside the
building is marked untraversable, so the true map (``World.to_ros``) shows it as unknown.
Every route keeps at least ``ROUTE_CLEARANCE_M`` from walls (the tests check the driven
trajectory).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slamcore.sim._kernels import flood_fill
from slamcore.sim.floorplan import EXTERIOR_WALL_M, INTERIOR_WALL_M, FloorPlan
from slamcore.sim.generator import generate_world, parse_generated_name
from slamcore.sim.hospital import build_hospital
from slamcore.sim.mapfile import world_from_ros_map
from slamcore.sim.world import World

DEFAULT_RESOLUTION_M = 0.025
WORLD_NAMES = ("hospital", "corridor", "loop", "office")


def make_world(name: str, seed: int = 0, resolution: float = DEFAULT_RESOLUTION_M) -> World:
    """Build a world by name, or load a ROS map when ``name`` is a ``.yaml`` path.

    ``seed`` varies the details (door states, furniture, recesses), never the route's rooms.
    A ROS map gets a generated exploration route (:func:`slamcore.sim.routes.exploration_route`).
    ``gen:KIND[:SEED]`` is a generated world (:func:`slamcore.sim.generator.generate_world`);
    its seed, when the name has none, is ``seed``.
    """
    if name.endswith((".yaml", ".yml")) or Path(name).suffix in (".yaml", ".yml"):
        return world_from_ros_map(name)
    generated = parse_generated_name(name, seed)
    if generated is not None:
        return generate_world(*generated, resolution=resolution)
    builders = {
        "hospital": _hospital,
        "corridor": _corridor,
        "loop": _loop,
        "office": _office,
    }
    if name not in builders:
        raise ValueError(
            f"unknown world {name!r}: choose one of {', '.join(WORLD_NAMES)}, "
            "gen:KIND[:SEED] or give a ROS map .yaml path"
        )
    return _mark_outside(builders[name](seed, resolution))


def _mark_outside(world: World) -> World:
    """Make the space outside the building (free cells connected to the grid's border)
    untraversable, so that the true map shows it as unknown, as a real map would."""
    free = ~world.occupied
    h, w = free.shape
    border_rows = np.concatenate((np.zeros(w), np.full(w, h - 1), np.arange(h), np.arange(h)))
    border_cols = np.concatenate((np.arange(w), np.arange(w), np.zeros(h), np.full(h, w - 1)))
    outside = flood_fill(free, border_rows.astype(np.int64), border_cols.astype(np.int64))
    world.traversable = ~outside
    return world


def _hospital(seed: int, resolution: float) -> World:
    occupied, origin, route, heading = build_hospital(resolution, seed)
    return World(
        "hospital",
        occupied,
        resolution,
        origin,
        route,
        heading,
        description="hospital ward: corridor, patient rooms, nurses' station, day room",
    )


def _corridor(seed: int, resolution: float) -> World:
    """60 m x 2.5 m corridor (45 m east, a corner, 15 m north), smooth walls: degenerate."""
    width = 2.5
    plan = FloorPlan(49.0, 22.0, resolution, (-2.0, -2.0))
    t = EXTERIOR_WALL_M
    # Long leg y in [0, 2.5], x in [0, 45]; short leg x in [42.5, 45], y up to 17.5.
    plan.segment(-t / 2, -t / 2, 45.0 + t / 2, -t / 2, t)
    plan.segment(-t / 2, width + t / 2, 42.5 - t / 2, width + t / 2, t)
    plan.segment(-t / 2, -t / 2, -t / 2, width + t / 2, t)
    plan.segment(45.0 + t / 2, -t / 2, 45.0 + t / 2, 17.5 + t / 2, t)
    plan.segment(42.5 - t / 2, width + t / 2, 42.5 - t / 2, 17.5 + t / 2, t)
    plan.segment(42.5 - t / 2, 17.5 + t / 2, 45.0 + t / 2, 17.5 + t / 2, t)
    c = width / 2
    route = [(1.5, c), (42.5, c), (43.75, 2.5), (43.75, 16.0), (43.75, 2.5), (42.5, c), (1.5, c)]
    return World(
        "corridor",
        plan.occupied,
        resolution,
        plan.origin,
        np.array(route),
        description="60 m x 2.5 m corridor with one corner and smooth walls",
    )


def _loop(seed: int, resolution: float) -> World:
    """A 40 m x 40 m square ring corridor, 2.5 m wide, with a few closed-door recesses."""
    rng = np.random.default_rng(seed)
    size, width = 40.0, 2.5
    plan = FloorPlan(size + 2.0, size + 2.0, resolution, (-1.0, -1.0))
    plan.outline(0.0, 0.0, size, size, EXTERIOR_WALL_M)
    # The inner block is walls only: a SLAM map can only ever see its faces.
    t = EXTERIOR_WALL_M
    plan.outline(width + t, width + t, size - width - t, size - width - t, t)
    # Door recesses 0.15 m deep in the outer wall, at seeded places along each side.
    for side in range(4):
        for along in np.sort(rng.uniform(5.0, size - 5.0, size=3)):
            a, b = along, along + 1.2
            box = {
                0: (a, -0.15, b, 0.0),
                1: (size, a, size + 0.15, b),
                2: (a, size, b, size + 0.15),
                3: (-0.15, a, 0.0, b),
            }[side]
            plan.box(*box, value=False)
    c = width / 2
    far = size - c
    a = 1.25  # 45-degree chamfers at the corners, for smooth turns
    route = [
        (6.0, c),
        (far - a, c),
        (far, c + a),
        (far, far - a),
        (far - a, far),
        (c + a, far),
        (c, far - a),
        (c, c + a),
        (c + a, c),
        (6.0, c),
    ]
    return World(
        "loop",
        plan.occupied,
        resolution,
        plan.origin,
        np.array(route),
        description="40 m x 40 m ring corridor",
    )


def _office(seed: int, resolution: float) -> World:
    """A 30 m x 20 m office floor: offices, a meeting room, a kitchen, open-plan desks."""
    rng = np.random.default_rng(seed)
    plan = FloorPlan(32.0, 22.0, resolution, (-1.0, -1.0))
    plan.outline(0.0, 0.0, 30.0, 20.0, EXTERIOR_WALL_M)
    w = INTERIOR_WALL_M
    # Five offices along the north wall, 6 m wide, doors 1.0 m.
    plan.segment(0.0, 16.0 - w / 2, 30.0, 16.0 - w / 2, w)
    for x in (6.0, 12.0, 18.0, 24.0):
        plan.segment(x, 16.0, x, 20.0, w)
    for x0 in (0.0, 6.0, 12.0, 18.0, 24.0):
        visited = x0 in (6.0, 18.0)
        angle = 90.0 if visited else float(rng.choice([0.0, 30.0, 90.0]))
        plan.door((x0 + 0.5, 16.0 - w / 2), (1.0, 0.0), (0.0, 1.0), 1.0, w, angle)
        plan.box(x0 + 2.0, 18.6, x0 + 4.0, 19.4)  # desk
        plan.disc(x0 + 3.0, 18.0, 0.25)  # chair
        plan.box(x0 + 5.3, 16.5, x0 + 5.8, 18.0)  # cabinet
    # Meeting room in the south-east corner, door in its west wall.
    plan.segment(22.0 - w / 2, 0.0, 22.0 - w / 2, 6.0, w)
    plan.segment(22.0, 6.0 + w / 2, 30.0, 6.0 + w / 2, w)
    plan.door((22.0 - w / 2, 2.0), (0.0, 1.0), (1.0, 0.0), 1.0, w, 90.0)
    plan.box(24.5, 2.2, 28.0, 3.8)
    for cx in (25.0, 26.2, 27.4):
        plan.disc(cx, 1.7, 0.22)
        plan.disc(cx, 4.3, 0.22)
    # Kitchen in the south-west corner: L-shaped counter and a table with chairs.
    plan.box(0.0, 0.0, 4.5, 0.7)
    plan.box(0.0, 0.7, 0.7, 4.0)
    plan.disc(3.0, 2.8, 0.45)
    for angle in (0.0, np.pi / 2, np.pi, 1.5 * np.pi):
        plan.disc(3.0 + 0.8 * np.cos(angle), 2.8 + 0.8 * np.sin(angle), 0.22)
    # Open plan: desk clusters with chairs on their long sides, pillars, shelves, plants.
    clusters = [(7.0, 2.5), (13.0, 2.5), (7.0, 9.5), (13.0, 9.5), (19.0, 9.5)]
    for x0, y0 in clusters:
        plan.box(x0, y0, x0 + 3.2, y0 + 1.6)
        for cx in (x0 + 0.8, x0 + 2.4):
            for cy in (y0 - 0.5, y0 + 2.1):
                if rng.random() < 0.8:
                    plan.disc(cx + float(rng.uniform(-0.15, 0.15)), cy, 0.25)
    for px, py in ((11.6, 7.9), (17.6, 7.9), (25.5, 10.5), (11.6, 12.6)):
        plan.box(px - 0.2, py - 0.2, px + 0.2, py + 0.2)
    plan.box(0.0, 7.0, 0.45, 13.0)  # bookshelves on the west wall
    plan.box(29.4, 12.0, 30.0, 13.2)  # printer
    for cx, cy in ((5.5, 15.3), (21.3, 15.3), (29.4, 7.4)):
        plan.disc(cx, cy, 0.3)
    route = [
        (3.0, 6.8),
        (20.5, 6.8),
        (20.5, 2.5),
        (23.2, 2.5),
        (20.5, 2.5),
        (20.5, 6.8),
        (27.6, 6.8),
        (27.6, 13.8),
        (19.0, 13.8),
        (19.0, 17.6),
        (19.0, 13.8),
        (7.0, 13.8),
        (7.0, 17.6),
        (7.0, 13.8),
        (2.5, 13.8),
        (2.5, 6.8),
        (3.0, 6.8),
    ]
    return World(
        "office",
        plan.occupied,
        resolution,
        plan.origin,
        np.array(route),
        description="office floor: offices, meeting room, kitchen, open-plan desks",
    )
