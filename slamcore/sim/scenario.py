"""A simulated scenario: a world by name plus the robot's sensors, noise, people and dropouts.

.. code-block:: python

    scenario = Scenario("gen:hospital_wing:7", seed=0, odometry="uncalibrated", people=4,
                        dropout=0.02)
    sim = scenario.simulator()          # a Simulator; sim.world is the generated world

The world name is anything :func:`slamcore.sim.worlds.make_world` takes (built-in, ``gen:...``
or a ROS map path); ``seed`` seeds the sensor noise and the people, not the world.
"""

from __future__ import annotations

from dataclasses import dataclass

from slamcore.sim.lidar import LIDAR_PRESETS
from slamcore.sim.odometry import OdometryNoise
from slamcore.sim.simulator import Simulator
from slamcore.sim.world import World
from slamcore.sim.worlds import make_world

#: Wheel odometry error models by name: a calibrated robot and a worn, never calibrated one.
ODOMETRY_PRESETS: dict[str, OdometryNoise] = {
    "calibrated": OdometryNoise(),
    "uncalibrated": OdometryNoise.uncalibrated(),
}


@dataclass(frozen=True)
class Scenario:
    """What one simulated drive is made of.

    ``odometry`` names an ``ODOMETRY_PRESETS`` entry, ``lidar`` a ``LIDAR_PRESETS`` entry;
    ``people`` walk beside the route (:mod:`slamcore.sim.people`); ``dropout`` is the per-beam
    dropout probability in [0, 1] (None keeps the LiDAR preset's).
    """

    world: str
    seed: int = 0
    odometry: str = "calibrated"
    lidar: str = "tim781"
    people: int = 0
    dropout: float | None = None

    def __post_init__(self) -> None:
        if self.odometry not in ODOMETRY_PRESETS:
            raise ValueError(f"unknown odometry preset {self.odometry!r}: {list(ODOMETRY_PRESETS)}")
        if self.lidar not in LIDAR_PRESETS:
            raise ValueError(f"unknown LiDAR preset {self.lidar!r}: {list(LIDAR_PRESETS)}")
        if self.people < 0:
            raise ValueError(f"people must be >= 0, got {self.people}")

    def simulator(self, world: World | None = None) -> Simulator:
        """The scenario's simulator, on ``world`` when given (else ``make_world(self.world)``)."""
        lidar = LIDAR_PRESETS[self.lidar]
        if self.dropout is not None:
            lidar = lidar.with_(dropout_probability=self.dropout)
        return Simulator(
            world if world is not None else make_world(self.world),
            lidar=lidar,
            odometry=ODOMETRY_PRESETS[self.odometry],
            seed=self.seed,
            people=self.people,
        )
