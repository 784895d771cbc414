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

    max_speed: float = 0.8  # m/s (hospital delivery robots drive 0.5 to 1.0 m/s)
    max_accel: float = 0.5  # m/s^2; braking up to twice this
    max_yaw_rate: float = 0.9  # rad/s
    max_yaw_accel: float = 1.5  # rad/s^2
    lookahead: float = 0.6  # m, pure pursuit lookahead distance
    sharp_turn: float = math.radians(60.0)  # rad: sharper corners stop and turn in place


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def integrate_arc(
    pose: tuple[float, float, float], v: float, omega: float, dt: float
) -> tuple[float, float, float]:
    """Exact pose after driving at constant ``v`` (m/s) and ``omega`` (rad/s) for ``dt`` s.

    Uses the chord form (length ``v dt sin(phi/2) / (phi/2)`` at heading ``theta + phi/2``,
    ``phi = omega dt``), which stays accurate for tiny turn rates.
    """
    x, y, theta = pose
    half = 0.5 * omega * dt
    chord = v * dt * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
    heading = theta + half
    return (x + chord * math.cos(heading), y + chord * math.sin(heading), _wrap(theta + 2.0 * half))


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
        # Plain floats: this runs at the control rate, where small numpy arrays are slow.
        self._points = [[(float(x), float(y)) for x, y in leg] for leg in self.legs]
        self._tails = []  # per leg: path length from the end of segment i to the leg's end
        for points in self._points:
            lengths = [math.dist(p, q) for p, q in zip(points[:-1], points[1:], strict=True)]
            self._tails.append([sum(lengths[i + 1 :]) for i in range(len(lengths))])
        self.finished = not self.legs
        self._leg = 0
        self._segment = 0
        self._mode = "turn"
        self._stopping = False

    # -- geometry of the current leg ------------------------------------------------------

    def _progress(self, x: float, y: float) -> tuple[float, float, float]:
        """Projection ``(px, py)`` of the position on the leg (advancing the segment index)
        and the distance left to the leg's end along it."""
        points = self._points[self._leg]
        while True:
            (ax, ay), (bx, by) = points[self._segment], points[self._segment + 1]
            abx, aby = bx - ax, by - ay
            t = ((x - ax) * abx + (y - ay) * aby) / (abx * abx + aby * aby)
            if t > 1.0 and self._segment + 2 < len(points):
                self._segment += 1
                continue
            t = min(max(t, 0.0), 1.0)
            break
        px, py = ax + t * abx, ay + t * aby
        remaining = math.hypot(bx - px, by - py) + self._tails[self._leg][self._segment]
        return px, py, remaining

    def _lookahead_point(self, px: float, py: float) -> tuple[float, float]:
        points = self._points[self._leg]
        distance = self.limits.lookahead
        i = self._segment
        while i + 1 < len(points):
            nx, ny = points[i + 1]
            step = math.hypot(nx - px, ny - py)
            if step >= distance:
                return px + (nx - px) * (distance / step), py + (ny - py) * (distance / step)
            distance -= step
            px, py = nx, ny
            i += 1
        return points[-1]

    # -- control --------------------------------------------------------------------------

    def _ramp(self, value: float, target: float, rate: float, dt: float) -> float:
        return value + min(max(target - value, -rate * dt), rate * dt)

    def command(
        self, pose: tuple[float, float, float], v: float, omega: float, dt: float
    ) -> tuple[float, float]:
        """Return ``(v, omega)`` for the next ``dt`` seconds."""
        lim = self.limits
        if self.finished:
            return 0.0, 0.0
        if self._mode == "turn":
            (ax, ay), (bx, by) = self._points[self._leg][:2]
            error = _wrap(math.atan2(by - ay, bx - ax) - pose[2])
            if abs(error) < _HEADING_TOLERANCE_RAD and abs(omega) <= lim.max_yaw_accel * dt:
                self._mode = "drive"
                return 0.0, 0.0
            # Fastest yaw rate from which the turn can still stop at the target heading.
            target = math.copysign(
                min(lim.max_yaw_rate, math.sqrt(2.0 * lim.max_yaw_accel * abs(error))), error
            )
            return 0.0, self._ramp(omega, target, 2.0 * lim.max_yaw_accel, dt)
        px, py, remaining = self._progress(pose[0], pose[1])
        if self._stopping or remaining <= _STOP_TOLERANCE_M:
            self._stopping = True
            v = max(v - 2.0 * lim.max_accel * dt, 0.0)
            omega = self._ramp(omega, 0.0, 2.0 * lim.max_yaw_accel, dt)
            if v == 0.0 and omega == 0.0:
                self._next_leg()
            return v, omega
        goal = self._lookahead_point(px, py)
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
