"""``slam sim WORLD``: simulate a drive and write a CARMEN log, ground truth and the true map."""

from __future__ import annotations

import dataclasses
from enum import StrEnum
from pathlib import Path

import numpy as np
import typer

from slamcore.cli.common import BagOut, console, friendly_errors, progress_bar
from slamcore.sim import (
    LIDAR_PRESETS,
    ROUTE_CLEARANCE_M,
    ImuNoise,
    OdometryNoise,
    Simulator,
    make_world,
)
from slamcore.sim.render import render_world


class LidarChoice(StrEnum):
    tim781 = "tim781"
    rplidar_a1 = "rplidar_a1"
    sick_lms = "sick_lms"


class OdometryChoice(StrEnum):
    calibrated = "calibrated"
    uncalibrated = "uncalibrated"
    perfect = "perfect"


class YawChoice(StrEnum):
    none = "none"
    integrated = "integrated"
    absolute = "absolute"


@friendly_errors
def sim_command(
    world: str = typer.Argument(
        ...,
        help="Built-in world (hospital, corridor, loop, office), a generated one "
        "(gen:KIND[:SEED], KIND hospital_wing, office, ring, atrium or random) "
        "or a ROS map .yaml path.",
    ),
    out: Path = typer.Option(Path("sim_out"), "--out", "-o", help="Output folder."),
    duration: float | None = typer.Option(
        None, "--duration", "-d", min=0.0, help="Simulated seconds (default: until the route ends)."
    ),
    lidar: LidarChoice = typer.Option(LidarChoice.tim781, "--lidar", help="LiDAR preset."),
    seed: int = typer.Option(0, "--seed", help="Seed of the world details and all noise."),
    slip: bool = typer.Option(False, "--slip/--no-slip", help="Wheel-slip events (1 per min)."),
    odom_rate: float = typer.Option(50.0, "--odom-rate", min=1.0, help="Odometry rate (Hz)."),
    range_noise: float | None = typer.Option(
        None, "--range-noise", min=0.0, help="LiDAR range noise std (m) (default: the preset's)."
    ),
    dropout: float | None = typer.Option(
        None,
        "--dropout",
        min=0.0,
        max=1.0,
        help="LiDAR dropout probability (default: the preset's).",
    ),
    sweep_motion: bool = typer.Option(
        False, "--sweep-motion", help="Beams measured during the sweep (motion distortion)."
    ),
    odometry_model: OdometryChoice = typer.Option(
        OdometryChoice.calibrated, "--odometry", help="Wheel odometry error model."
    ),
    imu_yaw: YawChoice = typer.Option(YawChoice.none, "--imu-yaw", help="IMU yaw output."),
    repeat: bool = typer.Option(False, "--repeat", help="Drive the route again until --duration."),
    people: int = typer.Option(
        0, "--people", min=0, help="People walking beside the route (seen, not in the map)."
    ),
    scan_clock_offset: float = typer.Option(
        0.0, "--scan-clock-offset", help="LiDAR clock offset (s): stamp + offset = true time."
    ),
    imu_clock_offset: float = typer.Option(
        0.0, "--imu-clock-offset", help="IMU clock offset (s): stamp + offset = true time."
    ),
    route: Path | None = typer.Option(
        None,
        "--route",
        help="Waypoints file, one 'x y' (m) per line, instead of the world's route.",
    ),
    name: str | None = typer.Option(
        None, "--name", help="File name stem (default: the world's name)."
    ),
    png: bool = typer.Option(True, "--png/--no-png", help="Also write a PNG of world and route."),
    bag_out: BagOut = None,
) -> None:
    """Simulate a robot driving WORLD's route; write NAME.clf, NAME.tum, NAME_map.yaml/.pgm."""
    sim_world = make_world(world, seed=seed)
    if route is not None:
        waypoints = np.loadtxt(route, ndmin=2, comments="#")
        if waypoints.shape[1] != 2 or waypoints.shape[0] < 2:
            raise ValueError(f"{route}: need at least two lines of 'x y', got {waypoints.shape}")
        clearance = sim_world.path_clearance(waypoints)
        if clearance < ROUTE_CLEARANCE_M:
            raise ValueError(
                f"{route}: the route passes {clearance:.2f} m from a wall or unknown space "
                f"(needs {ROUTE_CLEARANCE_M} m)"
            )
        sim_world.route = waypoints
        sim_world.start_heading = None
    lidar_model = LIDAR_PRESETS[lidar.value]
    if range_noise is not None:
        lidar_model = lidar_model.with_(range_noise_std=range_noise, range_noise_fraction=0.0)
    if dropout is not None:
        lidar_model = lidar_model.with_(dropout_probability=dropout)
    if sweep_motion:
        lidar_model = lidar_model.with_(sweep_motion=True)
    odometry = {
        OdometryChoice.calibrated: OdometryNoise,
        OdometryChoice.uncalibrated: OdometryNoise.uncalibrated,
        OdometryChoice.perfect: OdometryNoise.perfect,
    }[odometry_model]()
    if slip:
        odometry = dataclasses.replace(odometry, slip_rate_per_min=1.0)
    sim = Simulator(
        sim_world,
        lidar=lidar_model,
        odometry=odometry,
        imu=ImuNoise(yaw=imu_yaw.value),
        seed=seed,
        odom_rate_hz=odom_rate,
        repeat=repeat,
        people=people,
        clock_offsets={"scan": scan_clock_offset, "imu": imu_clock_offset},
    )
    if repeat and duration is None:
        raise ValueError("--repeat needs --duration")
    # File names: a generated world's "gen:KIND:SEED" becomes "gen_KIND_SEED".
    name = name or sim_world.name.replace(":", "_")
    bar = progress_bar()
    task = bar.add_task("simulating", total=duration, rate="")
    with bar:
        paths = sim.write(
            out,
            duration_s=duration,
            name=name,
            progress=lambda t: bar.update(task, completed=t, rate=f"{t:.0f} s simulated"),
            bag=bag_out,
        )
        bar.update(task, completed=duration if duration is not None else None)
    if png:
        truth = np.loadtxt(paths["truth"], usecols=(1, 2), ndmin=2)
        paths["png"] = render_world(sim_world, out / f"{name}.png", truth)
    for key, path in paths.items():
        console.print(f"{key:>9}: {path}")
    if sim.slip_events:
        console.print(f"{len(sim.slip_events)} wheel-slip events (listed in {paths['meta'].name})")


def register(app: typer.Typer) -> None:
    """Add ``slam sim`` to ``app``."""
    app.command("sim")(sim_command)
