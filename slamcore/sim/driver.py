"""A robot that drives routes handed to it while it runs, steering on its own pose estimate.

:class:`EstimateDriver` is the control loop of a delivery robot in the simulator
(``Simulator(driver=...)``): a fleet server hands it a route, it tracks the route with pure
pursuit (:class:`slamcore.sim.robot.RouteFollower`) on its *estimated* pose, and stops when the
route ends. The estimate is the latest localization pose carried forward by wheel odometry:
``estimate_now = estimate_at_scan (+) (odom_at_scan^-1 (+) odom_now)``, so the robot drives
where it believes it is, and localization errors show up as real deviations.
"""

from __future__ import annotations

import math

import numpy as np

from slamcore.sim.robot import DriveLimits, RouteFollower


def _compose(a, b):
    """Pose ``a (+) b`` (x, y, theta)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


def _inverse(a):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


class EstimateDriver:
    """Velocity commands along the current route, on the estimated pose (see the module)."""

    def __init__(self, limits: DriveLimits | None = None) -> None:
        self.limits = limits or DriveLimits()
        self._follower: RouteFollower | None = None
        #: Map-from-odometry correction: estimate (+) odometry^-1 at the last estimate.
        self._correction = (0.0, 0.0, 0.0)
        self._odom = (0.0, 0.0, 0.0)
        self._moving = False

    def set_route(self, waypoints: np.ndarray) -> None:
        """Drive ``waypoints`` (k, 2) m from where the robot stands (the first may be its place)."""
        waypoints = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
        here = np.array(self.estimate()[:2])
        route = np.vstack((here, waypoints[1:] if len(waypoints) > 1 else waypoints))
        self._follower = RouteFollower(route, self.limits)

    def clear(self) -> None:
        """Stop following (the robot brakes to a stop)."""
        self._follower = None

    def correct(self, estimate, odom) -> None:
        """A localization estimate (x, y, theta) taken at wheel-odometry pose ``odom``."""
        self._correction = _compose(tuple(estimate), _inverse(tuple(odom)))

    def estimate(self) -> tuple[float, float, float]:
        """The robot's belief of its pose now (m, rad)."""
        x, y, theta = _compose(self._correction, self._odom)
        return x, y, math.atan2(math.sin(theta), math.cos(theta))

    @property
    def arrived(self) -> bool:
        """The route is driven and the robot stands still."""
        return self._follower is not None and self._follower.finished and not self._moving

    @property
    def has_route(self) -> bool:
        return self._follower is not None

    def command(self, true_pose, odom_pose, v: float, omega: float, dt: float):
        """``(v, omega)`` for the next ``dt`` s; ``true_pose`` is not used (a real robot has
        none), ``odom_pose`` is the latest wheel-odometry reading."""
        self._odom = tuple(odom_pose)
        if self._follower is None:
            lim = self.limits
            v = (
                max(v - 2.0 * lim.max_accel * dt, 0.0)
                if v > 0
                else min(v + 2 * lim.max_accel * dt, 0.0)
            )
            step = 2.0 * lim.max_yaw_accel * dt
            omega = omega - min(max(omega, -step), step)
        else:
            v, omega = self._follower.command(self.estimate(), v, omega, dt)
        self._moving = v != 0.0 or omega != 0.0
        return v, omega
