"""The simulator: a robot driving a world's route, producing time-ordered sensor events.

Time
----
Simulated time starts at ``SIM_EPOCH_S`` (1e9 s, a Unix-like stamp; 2001-09-09) unless
``start_time`` says otherwise. The robot is controlled at ``CONTROL_RATE_HZ``; between control
steps it moves on exact circular arcs, so the true pose at any event time is exact. Sensors are
periodic from the start time: odometry at ``odom_rate_hz``, IMU at ``imu.rate_hz``, LiDAR at
``lidar.rate_hz``. Events at the same instant come out as odometry, IMU, then scan.

Frames
------
Ground truth is the base pose in the world frame. The odometry frame equals the world frame at
the start (as if odometry were reset at a known start pose), so estimates and maps built from
the simulated data can be compared with the truth and the true map without alignment.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slamcore.sim.output import write_run
from slamcore.sim.people import place_people, positions
from slamcore.sim.robot import DriveLimits, RouteFollower, integrate_arc
from slamcore.sim.sensors import (
    LIDAR_PRESETS,
    Imu,
    ImuNoise,
    LidarModel,
    OdometryNoise,
    SlipEvent,
    WheelOdometry,
)
from slamcore.sim.world import World
from slamcore.types import ImuSample, LaserScan, LaserSpec, Odometry, Pose2D

SIM_EPOCH_S = 1.0e9
CONTROL_RATE_HZ = 100.0
_EPS = 1e-9


@dataclass(frozen=True, slots=True)
class SimEvent:
    """One sensor message with the true base pose at its timestamp."""

    kind: str  # "odom" | "imu" | "scan"
    message: Odometry | ImuSample | LaserScan
    true_pose: Pose2D
    #: For odom and scan events: the wheel-odometry pose at the event time (for a scan, the
    #: latest reading advanced by the motion since, as a CARMEN logger interpolates it).
    odom_pose: Pose2D | None = None
    #: When the reading was taken, on the true clock (s); differs from the message's stamp
    #: only when the sensor has a clock offset.
    true_time: float = 0.0

    @property
    def timestamp(self) -> float:
        """The message's stamp (s), on the sensor's clock."""
        return self.message.timestamp


def _sweep_poses(history: deque, t_end: float, lidar: LidarModel) -> np.ndarray:
    """Base pose (n, 3) at each beam's time of a sweep ending at ``t_end`` (s from the start).

    ``history`` rows are ``(step_start, x, y, theta, v, omega)`` of consecutive control steps;
    times before the first row take the first row's pose (the robot stood still before it).
    """
    rows = np.array(history, dtype=np.float64)
    n = lidar.n_beams
    times = t_end - (n - 1 - np.arange(n)) * lidar.time_increment
    index = np.clip(np.searchsorted(rows[:, 0], times, side="right") - 1, 0, len(rows) - 1)
    start, x, y, theta, v, omega = rows[index].T
    tau = np.maximum(times - start, 0.0)
    half = 0.5 * omega * tau
    safe = np.where(np.abs(half) > 1e-12, half, 1.0)
    chord = v * tau * np.where(np.abs(half) > 1e-12, np.sin(safe) / safe, 1.0)
    heading = theta + half
    return np.column_stack(
        (x + chord * np.cos(heading), y + chord * np.sin(heading), theta + 2.0 * half)
    )


class TravelMeter:
    """The distance a sequence of true poses covers: the sum of the straight steps between
    consecutive poses (m), e.g. of the scans' ``true_pose`` ("after 5 m of travel")."""

    def __init__(self) -> None:
        self.driven = 0.0
        self._previous: Pose2D | None = None

    def add(self, pose: Pose2D) -> float:
        """Count the step from the last pose to ``pose``; returns the distance so far (m)."""
        if self._previous is not None:
            self.driven += math.hypot(pose.x - self._previous.x, pose.y - self._previous.y)
        self._previous = pose
        return self.driven


class Simulator:
    """Drive ``world.route`` and simulate LiDAR, wheel odometry and IMU with ground truth.

    Parameters
    ----------
    world : the world to drive in.
    lidar : LiDAR model (default ``LIDAR_PRESETS["tim781"]``).
    odometry, imu : error models (defaults: :class:`OdometryNoise`, :class:`ImuNoise`).
    seed : seeds every random draw; the same seed gives the same stream.
    odom_rate_hz : wheel odometry rate (Hz).
    limits : the robot's motion limits.
    repeat : when the route ends before ``duration_s``, drive it again (routes end where they
        start); otherwise the stream ends with the route.
    start_time : timestamp (s) of the first event (default ``SIM_EPOCH_S``).
    people : number of people walking beside the route (:mod:`slamcore.sim.people`); the
        LiDAR sees them, the true map does not hold them.
    clock_offsets : per sensor (``"odom"``, ``"imu"``, ``"scan"``), the offset (s) of its clock:
        a reading taken at true time ``t`` is stamped ``t - offset``, so ``stamp + offset`` is
        the true time (the sign of ``slamcore.fusion``'s ``*_clock_offset_s``). Events still
        come in the order they were taken, so stamps of different sensors may then disagree
        with that order by up to the offsets.
    driver : instead of the world's route, the robot obeys ``driver.command(true_pose,
        odom_pose, v, omega, dt) -> (v, omega)`` every control step (e.g.
        :class:`slamcore.sim.driver.EstimateDriver`, which a fleet server hands routes); the
        stream then needs a ``duration_s``.
    """

    def __init__(
        self,
        world: World,
        lidar: LidarModel | None = None,
        odometry: OdometryNoise | None = None,
        imu: ImuNoise | None = None,
        seed: int = 0,
        odom_rate_hz: float = 50.0,
        limits: DriveLimits | None = None,
        repeat: bool = False,
        start_time: float = SIM_EPOCH_S,
        people: int = 0,
        clock_offsets: dict[str, float] | None = None,
        driver=None,
    ) -> None:
        if not odom_rate_hz > 0.0:
            raise ValueError(f"odom_rate_hz must be positive, got {odom_rate_hz}")
        if world.route.shape[0] < 2:
            raise ValueError(f"world {world.name!r} needs a route of at least two waypoints")
        self.world = world
        self.lidar = lidar or LIDAR_PRESETS["tim781"]
        self.odometry = odometry or OdometryNoise()
        self.imu = imu or ImuNoise()
        self.seed = int(seed)
        self.odom_rate_hz = float(odom_rate_hz)
        self.limits = limits or DriveLimits()
        self.repeat = repeat
        self.start_time = float(start_time)
        self.slip_events: list[SlipEvent] = []
        if repeat and np.hypot(*(world.route[-1] - world.route[0])) > 0.5:
            raise ValueError("repeat=True needs a route that ends where it starts")
        self.clock_offsets = {"odom": 0.0, "imu": 0.0, "scan": 0.0}
        for sensor, offset in (clock_offsets or {}).items():
            if sensor not in self.clock_offsets:
                raise ValueError(f"clock_offsets: unknown sensor {sensor!r} (odom, imu, scan)")
            if not math.isfinite(offset):
                raise ValueError(f"clock_offsets[{sensor!r}] must be finite, got {offset}")
            self.clock_offsets[sensor] = float(offset)
        self.driver = driver
        self.people = place_people(world, people, self.seed)
        self._radii = np.array([p.radius for p in self.people], dtype=np.float64)

    def people_at(self, timestamp: float) -> np.ndarray:
        """Centres (m, (P, 2)) of the walking people at ``timestamp`` (s, stream time base)."""
        return positions(self.people, timestamp - self.start_time)

    @property
    def laser_spec(self) -> LaserSpec:
        """The simulated LiDAR's :class:`LaserSpec` (its mount pose included)."""
        return self.lidar.spec

    def stream(self, duration_s: float | None = None) -> Iterator[SimEvent]:
        """Yield events in time order, lazily; ``None`` runs until the route ends.

        A ``duration_s`` longer than the route keeps the robot standing at the route's end
        (sensors still report) unless ``repeat`` drives the route again. Each call starts over
        from the beginning with the same seed.
        """
        if duration_s is not None and not duration_s >= 0.0:
            raise ValueError(f"duration_s must be >= 0, got {duration_s}")
        if duration_s is None and (self.repeat or self.driver is not None):
            raise ValueError("repeat=True or a driver needs a duration_s")
        run = _Run(self)
        self.slip_events = run.wheels.slip_events
        dt = 1.0 / CONTROL_RATE_HZ
        periods = (1.0 / self.odom_rate_hz, 1.0 / self.imu.rate_hz, 1.0 / self.lidar.rate_hz)
        counts = [0, 0, 0]  # readings so far of odom, imu, scan
        next_times = [0.0, 0.0, 0.0]  # time (s from the start) of each sensor's next reading
        end_time = math.inf if duration_s is None else duration_s
        step = 0
        while True:
            step_start = step * dt
            step_end = step_start + dt
            run.control(step_start, dt)
            # Sensor events in [step_start, step_end), in time order; ties go odom, imu, scan.
            while True:
                t_odom, t_imu, t_scan = next_times
                kind = 0 if t_odom <= t_imu and t_odom <= t_scan else (1 if t_imu <= t_scan else 2)
                t_rel = next_times[kind]
                if t_rel >= step_end - _EPS or t_rel > end_time + _EPS:
                    break
                counts[kind] += 1
                next_times[kind] = counts[kind] * periods[kind]
                tau = max(t_rel - step_start, 0.0)
                if kind == 0:
                    yield run.odometry(t_rel, tau)
                elif kind == 1:
                    yield run.imu_sample(t_rel, tau)
                else:
                    yield run.scan(t_rel, tau)
            if step_end > end_time + _EPS:
                return
            if duration_s is None and run.finished:
                return
            run.advance(dt)
            step += 1

    def truth(self, duration_s: float | None = None) -> np.ndarray:
        """The true trajectory (n, 4) ``[t, x, y, theta]`` at every odometry and scan time
        (true clock)."""
        rows: list[tuple[float, float, float, float]] = []
        for e in self.stream(duration_s):
            if e.kind != "imu" and (not rows or rows[-1][0] != e.true_time):
                rows.append((e.true_time, e.true_pose.x, e.true_pose.y, e.true_pose.theta))
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    def write(
        self,
        out_dir: str | Path,
        duration_s: float | None = None,
        name: str | None = None,
        progress=None,
        bag: str | Path | None = None,
    ) -> dict[str, Path]:
        """Run the stream and write a CARMEN log, TUM ground truth and the true world map, and
        with ``bag`` a ROS bag of the same run.

        Returns ``{"log": .clf, "truth": .tum, "map": .yaml, "map_image": .pgm}``; see
        :func:`slamcore.sim.output.write_run`.
        """
        name = name or self.world.name
        bag = None if bag is None else Path(bag)
        return write_run(self, Path(out_dir), duration_s, name, progress, bag)


class _Run:
    """The state of one pass of :meth:`Simulator.stream`: robot, controller and sensors.

    Between control steps the robot drives at constant ``(v, omega)``; ``tau`` arguments are
    seconds since the start of the current step, ``t_rel`` seconds since the simulation start.
    """

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        odom_seq, imu_seq, lidar_seq = np.random.SeedSequence(sim.seed).spawn(3)
        self.lidar_rng = np.random.default_rng(lidar_seq)
        self.pose = sim.world.start_pose()
        self.wheels = WheelOdometry(
            sim.odometry, self.pose, np.random.default_rng(odom_seq), sim.start_time
        )
        self.imu = Imu(sim.imu, self.pose[2], np.random.default_rng(imu_seq))
        self.follower = RouteFollower(sim.world.route, sim.limits)
        self.v = self.omega = self.accel = 0.0
        self.distance = self.turn = 0.0  # true travel along the path (m), heading change (rad)
        self.last_odom = (0.0, 0.0, 0.0)  # (t_rel, distance, turn) at the last odometry reading
        lidar = sim.lidar
        sweep_s = (lidar.n_beams - 1) * lidar.time_increment
        # (step start, x, y, theta, v, omega) of recent control steps, for sweeping scans.
        self.history: deque = deque(maxlen=int(math.ceil(sweep_s * CONTROL_RATE_HZ)) + 2)

    @property
    def finished(self) -> bool:
        return self.follower.finished and self.v == 0.0 and self.omega == 0.0

    def control(self, step_start: float, dt: float) -> None:
        """Choose the velocities of the step that starts now."""
        if self.sim.driver is not None:
            v, omega = self.sim.driver.command(self.pose, self.wheels.pose, self.v, self.omega, dt)
        else:
            if self.follower.finished and self.sim.repeat:
                self.follower = RouteFollower(self.sim.world.route, self.sim.limits)
            v, omega = self.follower.command(self.pose, self.v, self.omega, dt)
        self.accel = (v - self.v) / dt
        self.v, self.omega = v, omega
        if self.sim.lidar.sweep_motion:
            self.history.append((step_start, *self.pose, v, omega))

    def advance(self, dt: float) -> None:
        """Move to the end of the step."""
        self.pose = integrate_arc(self.pose, self.v, self.omega, dt)
        self.distance += self.v * dt
        self.turn += self.omega * dt

    def _true(self, tau: float) -> tuple[float, float, float]:
        return integrate_arc(self.pose, self.v, self.omega, tau) if tau > 0.0 else self.pose

    def odometry(self, t_rel: float, tau: float) -> SimEvent:
        distance, turn = self.distance + self.v * tau, self.turn + self.omega * tau
        t_last, distance_last, turn_last = self.last_odom
        start_time = self.sim.start_time
        moved, turned = self.wheels.advance(
            distance - distance_last, turn - turn_last, start_time + t_last, start_time + t_rel
        )
        span = t_rel - t_last
        x, y, theta = self.wheels.pose
        # Trusted values: the plain constructors skip the edge validation.
        message = Odometry(
            start_time + t_rel - self.sim.clock_offsets["odom"],
            x,
            y,
            theta,
            moved / span if span > 0.0 else 0.0,
            turned / span if span > 0.0 else 0.0,
        )
        self.last_odom = (t_rel, distance, turn)
        true_pose = Pose2D(*self._true(tau))
        return SimEvent("odom", message, true_pose, message.pose, start_time + t_rel)

    def imu_sample(self, t_rel: float, tau: float) -> SimEvent:
        true = self._true(tau)
        gyro, ax, ay, yaw = self.imu.measure(self.omega, self.accel, self.v, true[2])
        true_time = self.sim.start_time + t_rel
        message = ImuSample(true_time - self.sim.clock_offsets["imu"], gyro, ax, ay, yaw)
        return SimEvent("imu", message, Pose2D(*true), None, true_time)

    def scan(self, t_rel: float, tau: float) -> SimEvent:
        sim, lidar = self.sim, self.sim.lidar
        true = self._true(tau)
        beam_poses = _sweep_poses(self.history, t_rel, lidar) if lidar.sweep_motion else true
        discs = (positions(sim.people, t_rel), sim._radii) if sim.people else None
        ranges = lidar.measure(lidar.true_ranges(sim.world, beam_poses, discs), self.lidar_rng)
        ranges.setflags(write=False)
        message = LaserScan(
            sim.start_time + t_rel - sim.clock_offsets["scan"],
            lidar.angle_min,
            lidar.angle_increment,
            lidar.range_min,
            lidar.range_max,
            ranges,
        )
        # The odometry pose at the scan: the last reading advanced by the true motion since.
        moved = self.distance + self.v * tau - self.last_odom[1]
        turned = self.turn + self.omega * tau - self.last_odom[2]
        x, y, theta = self.wheels.pose
        odom_pose = Pose2D(
            x + moved * math.cos(theta + turned / 2.0),
            y + moved * math.sin(theta + turned / 2.0),
            (theta + turned + math.pi) % (2.0 * math.pi) - math.pi,
        )
        return SimEvent("scan", message, Pose2D(*true), odom_pose, sim.start_time + t_rel)
