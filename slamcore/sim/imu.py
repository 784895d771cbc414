"""A MEMS IMU: gyro with scale error, bias random walk and noise; accelerometer; yaw."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from slamcore.sim.draws import NormalDraws


@dataclass(frozen=True)
class ImuNoise:
    """A MEMS IMU at ``rate_hz``.

    Gyro z: true yaw rate times ``1 + gyro_scale_error`` + bias + white noise. The bias starts
    at ``gyro_bias`` (rad/s) and
    random-walks with ``gyro_bias_walk`` (rad/s/sqrt(s)); the white noise has density
    ``gyro_noise_density`` (rad/s/sqrt(Hz)), i.e. per-sample std ``density * sqrt(rate_hz)``.
    Accelerometer (when ``accelerometer``): body-frame x (dv/dt) and y (centripetal v*omega),
    gravity-free on a level floor, plus ``accel_bias`` (m/s^2) and white noise of density
    ``accel_noise_density`` (m/s^2/sqrt(Hz)).
    Yaw: ``"none"``; ``"integrated"``: the integral of the measured gyro from the true start
    heading (drifts with the bias, like a gyro-only AHRS); ``"absolute"``: true yaw plus white
    noise of std ``yaw_noise`` (rad), like a magnetometer-aided AHRS.
    """

    rate_hz: float = 100.0  # Hz, > 0
    gyro_bias: float = 0.002  # rad/s at the start
    gyro_bias_walk: float = 1.0e-4  # rad/s/sqrt(s)
    gyro_noise_density: float = 2.0e-4  # rad/s/sqrt(Hz)
    accelerometer: bool = True
    accel_bias: tuple[float, float] = (0.02, -0.01)  # m/s^2, (x, y)
    accel_noise_density: float = 2.0e-3  # m/s^2/sqrt(Hz)
    yaw: str = "none"  # "none" | "integrated" | "absolute"
    yaw_noise: float = 0.01  # rad, for "absolute"
    gyro_scale_error: float = 0.0  # fraction

    def __post_init__(self) -> None:
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz}")
        if self.yaw not in ("none", "integrated", "absolute"):
            raise ValueError(f"yaw must be 'none', 'integrated' or 'absolute', got {self.yaw!r}")

    @classmethod
    def perfect(cls, rate_hz: float = 100.0) -> ImuNoise:
        return cls(rate_hz, 0.0, 0.0, 0.0, True, (0.0, 0.0), 0.0, "absolute", 0.0)


class Imu:
    """Stateful IMU simulation (bias random walk, integrated yaw)."""

    def __init__(self, noise: ImuNoise, start_yaw: float, rng: np.random.Generator) -> None:
        self.noise = noise
        self.normals = NormalDraws(rng)
        self.bias = noise.gyro_bias
        self.yaw = start_yaw
        self.dt = 1.0 / noise.rate_hz

    def measure(self, yaw_rate: float, accel: float, speed: float, true_yaw: float):
        """Return ``(gyro_z, accel_x, accel_y, yaw)``; accelerations/yaw may be None."""
        n = self.noise
        draw = self.normals.take
        self.bias += n.gyro_bias_walk * math.sqrt(self.dt) * draw()
        gyro = (
            yaw_rate * (1.0 + n.gyro_scale_error)
            + self.bias
            + n.gyro_noise_density * math.sqrt(n.rate_hz) * draw()
        )
        self.yaw += gyro * self.dt
        accel_x = accel_y = yaw = None
        if n.accelerometer:
            sigma = n.accel_noise_density * math.sqrt(n.rate_hz)
            accel_x = accel + n.accel_bias[0] + sigma * draw()
            accel_y = speed * yaw_rate + n.accel_bias[1] + sigma * draw()
        if n.yaw == "integrated":
            yaw = self.yaw = (self.yaw + math.pi) % (2.0 * math.pi) - math.pi
        elif n.yaw == "absolute":
            yaw = (true_yaw + n.yaw_noise * draw() + math.pi) % (2.0 * math.pi) - math.pi
        return gyro, accel_x, accel_y, yaw
