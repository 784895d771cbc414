"""A differential-drive robot that follows a route like a careful hospital delivery robot.

The route is split into legs at corners sharper than ``DriveLimits.sharp_turn``. On each leg
the robot tracks the polyline with pure pursuit (Coulter 1992, "Implementation of the pure
pursuit path tracking algorithm"): curvature ``2 sin(alpha) / L`` towards the point one
lookahead ``L`` ahead on the path. It slows for curvature and for the leg's end
(``v <= sqrt(2 a d)``), stops, turns in place towards the next leg, and drives on. Speed and
yaw rate obey acceleration limits, so the motion is smooth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_STOP_TOLERANCE_M = 0.01
_HEADING_TOLERANCE_RAD = math.radians(0.3)


@dataclass(frozen=True)
class DriveLimits:
    """Motion limits (m/s, m/s^2, rad/s, rad/s^2) and path-tracking settings (m, rad)."""

    max_speed: float = 0.8
    max_accel: float = 0.5
    max_yaw_rate: float = 0.9
    max_yaw_accel: float = 1.5
    lookahead: float = 0.6
    sharp_turn: float = math.radians(60.0)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def integrate_arc(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """Exact pose after driving at constant ``v`` (m/s) and ``omega`` (rad/s) for ``dt`` s."""
    x, y, theta = pose
    if abs(omega) < 1e-9:
        return np.array([x + v * dt * math.cos(theta), y + v * dt * math.sin(theta), theta])
    new_theta = theta + omega * dt
    radius = v / omega
    return np.array(
        [
            x + radius * (math.sin(new_theta) - math.sin(theta)),
            y - radius * (math.cos(new_theta) - math.cos(theta)),
            _wrap(new_theta),
        ]
    )


def split_legs(route: np.ndarray, sharp_turn: float) -> list[np.ndarray]:
    """Split a waypoint polyline (k, 2) into legs at corners sharper than ``sharp_turn``."""
    points = [np.asarray(route[0], dtype=np.float64)]
    for p in np.asarray(route, dtype=np.float64)[1:]:
        if np.hypot(*(p - points[-1])) > 1e-6:
            points.append(p)
    legs, current = [], [points[0]]
    for i in range(1, len(points)):
        current.append(points[i])
        if i + 1 < len(points):
            a = points[i] - points[i - 1]
            b = points[i + 1] - points[i]
            turn = abs(_wrap(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0])))
            if turn > sharp_turn:
                legs.append(np.array(current))
                current = [points[i]]
    if len(current) > 1:
        legs.append(np.array(current))
    return legs


class RouteFollower:
    """Velocity commands that drive a differential-drive robot along a route.

    Call :meth:`command` once per control step with the true pose and the current velocities;
    it returns the (limited) velocities for the next step. :attr:`finished` turns True once
    the robot has stopped at the end of the last leg.
    """

    def __init__(self, route: np.ndarray, limits: DriveLimits | None = None) -> None:
        self.limits = limits or DriveLimits()
        self.legs = split_legs(np.asarray(route, dtype=np.float64), self.limits.sharp_turn)
        self.finished = not self.legs
        self._leg = 0
        self._segment = 0
        self._mode = "turn"
        self._stopping = False

    # -- geometry of the current leg ------------------------------------------------------

    def _progress(self, position: np.ndarray) -> tuple[np.ndarray, float]:
        """Projection of ``position`` on the leg (advancing the segment index) and distance
        left to the leg's end along it."""
        leg = self.legs[self._leg]
        while True:
            a, b = leg[self._segment], leg[self._segment + 1]
            ab = b - a
            t = float(np.dot(position - a, ab) / np.dot(ab, ab))
            if t > 1.0 and self._segment + 2 < len(leg):
                self._segment += 1
                continue
            t = min(max(t, 0.0), 1.0)
            break
        projection = a + t * ab
        remaining = float(np.hypot(*(b - projection)))
        for i in range(self._segment + 1, len(leg) - 1):
            remaining += float(np.hypot(*(leg[i + 1] - leg[i])))
        return projection, remaining

    def _lookahead_point(self, projection: np.ndarray) -> np.ndarray:
        leg = self.legs[self._leg]
        distance = self.limits.lookahead
        point, i = projection, self._segment
        while i + 1 < len(leg):
            step = float(np.hypot(*(leg[i + 1] - point)))
            if step >= distance:
                return point + (leg[i + 1] - point) * (distance / step)
            distance -= step
            point = leg[i + 1]
            i += 1
        return leg[-1]

    # -- control --------------------------------------------------------------------------

    def _ramp(self, value: float, target: float, rate: float, dt: float) -> float:
        return value + min(max(target - value, -rate * dt), rate * dt)

    def command(self, pose: np.ndarray, v: float, omega: float, dt: float) -> tuple[float, float]:
        """Return ``(v, omega)`` for the next ``dt`` seconds."""
        lim = self.limits
        if self.finished:
            return 0.0, 0.0
        leg = self.legs[self._leg]
        if self._mode == "turn":
            direction = leg[1] - leg[0]
            error = _wrap(math.atan2(direction[1], direction[0]) - pose[2])
            if abs(error) < _HEADING_TOLERANCE_RAD and abs(omega) <= lim.max_yaw_accel * dt:
                self._mode = "drive"
                return 0.0, 0.0
            # Fastest yaw rate from which the turn can still stop at the target heading.
            target = math.copysign(
                min(lim.max_yaw_rate, math.sqrt(2.0 * lim.max_yaw_accel * abs(error))), error
            )
            return 0.0, self._ramp(omega, target, 2.0 * lim.max_yaw_accel, dt)
        projection, remaining = self._progress(pose[:2])
        if self._stopping or remaining <= _STOP_TOLERANCE_M:
            self._stopping = True
            v = max(v - 2.0 * lim.max_accel * dt, 0.0)
            omega = self._ramp(omega, 0.0, 2.0 * lim.max_yaw_accel, dt)
            if v == 0.0 and omega == 0.0:
                self._next_leg()
            return v, omega
        goal = self._lookahead_point(projection)
        dx, dy = goal[0] - pose[0], goal[1] - pose[1]
        alpha = _wrap(math.atan2(dy, dx) - pose[2])
        curvature = 2.0 * math.sin(alpha) / max(math.hypot(dx, dy), 1e-6)
        target_v = min(lim.max_speed, math.sqrt(2.0 * lim.max_accel * remaining))
        if abs(curvature) > 1e-9:
            target_v = min(target_v, lim.max_yaw_rate / abs(curvature))
        if abs(alpha) > math.pi / 2:
            target_v = 0.0
        v = self._ramp(v, target_v, lim.max_accel if target_v > v else 2.0 * lim.max_accel, dt)
        omega_target = (
            v * curvature if abs(alpha) <= math.pi / 2 else math.copysign(lim.max_yaw_rate, alpha)
        )
        omega_target = min(max(omega_target, -lim.max_yaw_rate), lim.max_yaw_rate)
        return v, self._ramp(omega, omega_target, lim.max_yaw_accel, dt)

    def _next_leg(self) -> None:
        self._leg += 1
        self._segment = 0
        self._mode = "turn"
        self._stopping = False
        if self._leg >= len(self.legs):
            self.finished = True
