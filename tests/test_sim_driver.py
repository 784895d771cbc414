"""The estimate-driven robot (``Simulator(driver=EstimateDriver())``) steers on its belief."""

from __future__ import annotations

import numpy as np
import pytest

from slamcore.sim import Simulator, make_world
from slamcore.sim.driver import EstimateDriver


def _drive(belief_offset: tuple[float, float]) -> np.ndarray:
    world = make_world("hospital", seed=0)
    driver = EstimateDriver()
    start = world.start_pose()  # (24.0, 9.3) facing south; odometry starts there too
    believed = (start[0] + belief_offset[0], start[1] + belief_offset[1], start[2])
    driver.correct(believed, start)
    goal = (believed[0], believed[1] - 1.8)
    driver.set_route(np.array([believed[:2], goal, (goal[0] + 6.0, goal[1])]))
    last = None
    for event in Simulator(world, seed=0, driver=driver).stream(duration_s=40.0):
        last = event.true_pose
        if driver.arrived:
            break
    assert driver.arrived
    return np.array([last.x, last.y])


def test_the_robot_drives_to_where_it_believes_the_route_ends():
    truthful = _drive((0.0, 0.0))
    np.testing.assert_allclose(truthful, [30.0, 7.5], atol=0.1)
    # Believing itself 0.4 m east of the truth, it stops 0.4 m west of the route's end.
    fooled = _drive((0.4, 0.0))
    np.testing.assert_allclose(fooled, [30.0, 7.5], atol=0.1)


def test_without_a_route_the_robot_stands_still_and_a_driver_needs_a_duration():
    world = make_world("hospital", seed=0)
    sim = Simulator(world, seed=0, driver=EstimateDriver())
    poses = [e.true_pose for e in sim.stream(duration_s=2.0) if e.kind == "odom"]
    assert max(abs(p.x - poses[0].x) + abs(p.y - poses[0].y) for p in poses) == 0.0
    with pytest.raises(ValueError, match="duration_s"):
        next(sim.stream())
