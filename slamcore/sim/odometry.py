"""Differential-drive wheel odometry with systematic errors, random walk noise and wheel slip."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.sim.draws import NormalDraws


@dataclass(frozen=True)
class OdometryNoise:
    """Differential-drive wheel odometry errors.

    The defaults are a calibrated robot (see :meth:`uncalibrated` for one that is not).

    Systematic (Borenstein's UMBmark error types):
    - ``wheel_radius_error``: the odometry's nominal wheel radius is this fraction larger than
      the true one, so distances read long by that fraction.
    - ``wheel_radius_mismatch``: the right wheel reads this fraction more than the left (half
      each way), which bends straight lines.
    - ``track_width_error``: the nominal track width is this fraction larger than the true
      ``track_width``, so turns read short.

    Random, per odometry interval, growing with the square root of the motion (a random walk):
    distance std ``translation_noise * sqrt(|d|)`` (m), heading std
    ``sqrt(rotation_noise^2 |dtheta| + rotation_per_distance^2 |d|)`` (rad).

    Wheel slip: events arrive as a Poisson process at ``slip_rate_per_min`` per minute of
    simulated time; each lasts ``slip_duration_s`` (uniform in the range) and makes one wheel
    (left or right, equally likely) read ``1 + f`` times its true travel, ``f`` uniform in
    ``slip_fraction``. ``slip_rate_per_min = 0`` (the default) means no slip.
    """

    wheel_radius_error: float = 0.005  # fraction
    wheel_radius_mismatch: float = 0.0005  # fraction, right minus left
    track_width_error: float = 0.01  # fraction
    track_width: float = 0.45  # m, the true distance between the wheels
    translation_noise: float = 0.01  # m / sqrt(m)
    rotation_noise: float = 0.02  # rad / sqrt(rad)
    rotation_per_distance: float = 0.005  # rad / sqrt(m)
    slip_rate_per_min: float = 0.0  # events per minute, >= 0
    slip_duration_s: tuple[float, float] = (0.3, 1.0)  # s, uniform range
    slip_fraction: tuple[float, float] = (0.1, 0.4)  # over-read of the slipping wheel

    @classmethod
    def perfect(cls) -> OdometryNoise:
        """Odometry that reports the true motion exactly."""
        return cls(0.0, 0.0, 0.0, 0.45, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def uncalibrated(cls) -> OdometryNoise:
        """A robot whose odometry was never calibrated (UMBmark-style errors before
        calibration): distances 1 % long, wheels 0.3 % unequal, track width 3 % off."""
        return cls(wheel_radius_error=0.01, wheel_radius_mismatch=0.003, track_width_error=0.03)


@dataclass(frozen=True)
class SlipEvent:
    """One wheel-slip event: time span (s), wheel (``"left"``/``"right"``), over-read fraction."""

    start: float
    end: float
    wheel: str
    fraction: float


class WheelOdometry:
    """Integrates measured wheel travel into an odometry pose (x, y, theta)."""

    def __init__(
        self, noise: OdometryNoise, origin: np.ndarray, rng: np.random.Generator, t0: float
    ) -> None:
        self.noise = noise
        self.pose = np.asarray(origin, dtype=np.float64).copy()
        self.rng = rng
        self.normals = NormalDraws(rng)
        self.slip_events: list[SlipEvent] = []
        self._next_slip = self._draw_next_slip(t0)

    def _draw_next_slip(self, after: float) -> float:
        rate = self.noise.slip_rate_per_min / 60.0
        return math.inf if rate <= 0.0 else after + float(self.rng.exponential(1.0 / rate))

    def _slip_factors(self, t0: float, t1: float) -> tuple[float, float]:
        """Encoder over-read factors (right, left) for an interval, scaled by its slip overlap."""
        while self._next_slip <= t1:
            start = self._next_slip
            duration = float(self.rng.uniform(*self.noise.slip_duration_s))
            wheel = "right" if self.rng.random() < 0.5 else "left"
            fraction = float(self.rng.uniform(*self.noise.slip_fraction))
            self.slip_events.append(SlipEvent(start, start + duration, wheel, fraction))
            self._next_slip = self._draw_next_slip(start + duration)
        right = left = 1.0
        span = t1 - t0
        for event in self.slip_events[-3:]:
            overlap = min(t1, event.end) - max(t0, event.start)
            if overlap > 0.0 and span > 0.0:
                extra = event.fraction * overlap / span
                if event.wheel == "right":
                    right += extra
                else:
                    left += extra
        return right, left

    def advance(self, distance: float, turn: float, t0: float, t1: float) -> tuple[float, float]:
        """Apply a true motion (``distance`` m along the path, ``turn`` rad) over [t0, t1].

        Returns the measured ``(distance, turn)`` and updates :attr:`pose`.
        """
        n = self.noise
        half_track = n.track_width / 2.0
        right_true = distance + turn * half_track
        left_true = distance - turn * half_track
        slip_right, slip_left = self._slip_factors(t0, t1)
        scale = 1.0 + n.wheel_radius_error
        right = right_true * scale * (1.0 + n.wheel_radius_mismatch / 2.0) * slip_right
        left = left_true * scale * (1.0 - n.wheel_radius_mismatch / 2.0) * slip_left
        measured_distance = (right + left) / 2.0
        measured_turn = (right - left) / (n.track_width * (1.0 + n.track_width_error))
        if distance != 0.0 or turn != 0.0:
            measured_distance += (
                n.translation_noise * math.sqrt(abs(distance)) * self.normals.take()
            )
            measured_turn += (
                math.sqrt(
                    n.rotation_noise**2 * abs(turn) + n.rotation_per_distance**2 * abs(distance)
                )
                * self.normals.take()
            )
        heading = self.pose[2] + measured_turn / 2.0
        self.pose[0] += measured_distance * math.cos(heading)
        self.pose[1] += measured_distance * math.sin(heading)
        self.pose[2] = (self.pose[2] + measured_turn + math.pi) % (2.0 * math.pi) - math.pi
        return measured_distance, measured_turn
