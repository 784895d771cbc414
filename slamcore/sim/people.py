"""People walking in the world: moving obstacles the LiDAR sees but the true map does not hold.

Each person is a disc (legs and body at LiDAR height) walking back and forth along a straight
path beside the robot's route, at walking speed, pausing at each end. Their motion is fixed in
advance by the seed and does not react to the robot; paths keep ``PATH_OFFSET_M`` beside the
route so that they pass the robot rather than walk through it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.sim.world import World

PERSON_RADIUS_M = 0.22
PATH_OFFSET_M = 0.8
MIN_PATH_M = 3.0


@dataclass(frozen=True)
class Person:
    """One walker: path end points (m), speed (m/s), pause at each end (s), phase (s)."""

    start: tuple[float, float]
    end: tuple[float, float]
    speed: float
    pause: float
    phase: float
    radius: float = PERSON_RADIUS_M

    def position(self, t: float) -> tuple[float, float]:
        """Position (m) at time ``t`` (s from the start of the simulation)."""
        length = math.dist(self.start, self.end)
        walk = length / self.speed
        cycle = 2.0 * (walk + self.pause)
        u = (t + self.phase) % cycle
        if u < walk:
            f = u / walk
        elif u < walk + self.pause:
            f = 1.0
        elif u < 2.0 * walk + self.pause:
            f = 1.0 - (u - walk - self.pause) / walk
        else:
            f = 0.0
        return (
            self.start[0] + f * (self.end[0] - self.start[0]),
            self.start[1] + f * (self.end[1] - self.start[1]),
        )


def place_people(world: World, count: int, seed: int) -> list[Person]:
    """``count`` walkers on paths offset ``PATH_OFFSET_M`` to either side of route segments.

    A path is kept only when the person's disc stays 0.1 m clear of walls along all of it.
    Raises ``ValueError`` when the route has no room for walkers.
    """
    if count <= 0:
        return []
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x9E0]))
    route = world.route
    candidates = []
    for a, b in zip(route[:-1], route[1:], strict=True):
        length = float(np.hypot(*(b - a)))
        if length < MIN_PATH_M:
            continue
        normal = np.array([-(b - a)[1], (b - a)[0]]) / length
        for side in (-1.0, 1.0):
            offset = side * PATH_OFFSET_M * normal
            path = np.array([a + offset, b + offset])
            if world.path_clearance(path) >= PERSON_RADIUS_M + 0.1:
                candidates.append(path)
    if not candidates:
        raise ValueError(f"world {world.name!r} has no room beside its route for people")
    people = []
    for _ in range(count):
        path = candidates[int(rng.integers(len(candidates)))]
        # Walk a random stretch of the path, at least MIN_PATH_M long.
        length = float(np.hypot(*(path[1] - path[0])))
        span = float(rng.uniform(MIN_PATH_M, length))
        first = float(rng.uniform(0.0, length - span))
        direction = (path[1] - path[0]) / length
        start = path[0] + first * direction
        end = start + span * direction
        people.append(
            Person(
                start=(float(start[0]), float(start[1])),
                end=(float(end[0]), float(end[1])),
                speed=float(rng.uniform(0.9, 1.4)),
                pause=float(rng.uniform(1.0, 6.0)),
                phase=float(rng.uniform(0.0, 60.0)),
            )
        )
    return people


def positions(people: list[Person], t: float) -> np.ndarray:
    """Centres (m, float64 (P, 2)) of all people at time ``t``."""
    return np.array([p.position(t) for p in people], dtype=np.float64).reshape(-1, 2)
