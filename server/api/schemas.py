"""Request and response bodies of the HTTP API (one naming family per resource)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from slamcore.types import ImuSample, Odometry

# Numbers are strict: JSON numbers only, so ``true`` or ``"1"`` is a 422, not 1.0.
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
OptionalFinite = Annotated[float | None, Field(default=None, strict=True, allow_inf_nan=False)]
Reading = Annotated[float, Field(strict=True)]  # a range or intensity: NaN and inf allowed
Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$", max_length=64)]
RobotId = Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}$", max_length=64)]
MAX_BEAMS = 16384
MAX_BATCH = 2000
NAME_MAX_BYTES = 255  # longest file or folder name (Linux NAME_MAX)


def _check_path_parts(path: str) -> str:
    if any(len(part.encode()) > NAME_MAX_BYTES for part in path.split("/")):
        raise ValueError(f"each part of the path must be at most {NAME_MAX_BYTES} bytes")
    return path


LogPath = Annotated[str, Field(max_length=512), AfterValidator(_check_path_parts)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


# --- sensors -------------------------------------------------------------------------------


class MountIn(Strict):
    """Pose of the laser in the robot base frame (m, rad)."""

    x: Finite = 0.0
    y: Finite = 0.0
    theta: Finite = 0.0


class LaserSpecIn(Strict):
    """Geometry of the session's 2-D laser (m, rad). Scans must match it."""

    n_beams: int = Field(ge=1, le=MAX_BEAMS)
    angle_min: Finite
    angle_increment: Finite
    range_min: Finite = Field(0.0, ge=0)
    range_max: Finite = Field(30.0, gt=0)
    mount: MountIn = Field(default_factory=MountIn)


class OdometryIn(Strict):
    """Wheel odometry: base pose in the odometry frame, optional speeds (m, rad, s)."""

    timestamp: Finite
    x: Finite
    y: Finite
    theta: Finite
    v: OptionalFinite = None
    omega: OptionalFinite = None

    def to_message(self) -> Odometry:
        """The engine's message; raises ``SensorDataError`` naming a field it refuses."""
        return Odometry.create(**self.model_dump())


class ImuIn(Strict):
    """IMU sample: yaw rate (rad/s), optional accelerations (m/s^2) and absolute yaw (rad)."""

    timestamp: Finite
    gyro_z: Finite
    accel_x: OptionalFinite = None
    accel_y: OptionalFinite = None
    yaw: OptionalFinite = None

    def to_message(self) -> ImuSample:
        """The engine's message; raises ``SensorDataError`` naming a field it refuses."""
        return ImuSample.create(**self.model_dump())


class ScanIn(Strict):
    """One laser scan. Geometry defaults to the session's laser; null/NaN/inf = no return."""

    timestamp: Finite
    ranges: list[Reading | None] = Field(min_length=1, max_length=MAX_BEAMS)
    angle_min: OptionalFinite = None
    angle_increment: OptionalFinite = None
    range_min: OptionalFinite = None
    range_max: OptionalFinite = None
    intensities: list[Reading | None] | None = Field(None, max_length=MAX_BEAMS)


OdometryBody = OdometryIn | Annotated[list[OdometryIn], Field(min_length=1, max_length=MAX_BATCH)]
ImuBody = ImuIn | Annotated[list[ImuIn], Field(min_length=1, max_length=MAX_BATCH)]
ScanBody = ScanIn | Annotated[list[ScanIn], Field(min_length=1, max_length=MAX_BATCH)]


class PosePublic(BaseModel):
    """The pose a scan produced: map frame (m, rad), covariance row-major 3x3 over x, y, theta."""

    timestamp: float | None
    x: float | None = Field(description="null only if the engine produced a non-finite value")
    y: float | None
    theta: float | None
    covariance: list[float | None]
    n_effective: float | None = None
    updated: bool = False
    filter_update_pending: bool = Field(
        False,
        description=(
            "The scan triggered a filter update that runs after this reply (setting "
            "defer_filter_updates): the pose is the tracked one, the update's comes with the "
            "session's next poses"
        ),
    )
    filter_update: Literal["pending", "running", "postponed"] | None = Field(
        None,
        description=(
            "pending: as filter_update_pending; running: tracked while the last update runs "
            "in its own thread (setting background_filter_updates), against the map before it; "
            "postponed: an update was due but the last one still runs, so it comes with a "
            "later scan; null: no update in flight"
        ),
    )
    match_score: float | None = None
    elapsed_s: float | None = None
    latency_s: float | None = Field(None, description="Receive-to-pose time of this scan (s).")
    resumed: bool = Field(
        False,
        description=(
            "The first pose after the session's engine was lost with its node and resumed from "
            "its last checkpoint on another (backend ray); the session's status says resumed"
        ),
    )
    sensor_weights: dict[str, float | None] = Field(default_factory=dict)
    localizationScore: float | None = Field(  # noqa: N815 (VDA 5050's name)
        None,
        description=(
            "VDA 5050 localizationScore in [0, 1] (localization sessions; null when mapping): "
            "fraction of beams ending on a mapped wall times a factor of the particle spread"
        ),
    )
    positionInitialized: bool | None = Field(  # noqa: N815 (VDA 5050's name)
        None,
        description="VDA 5050 positionInitialized: the particles agree on one pose (localization)",
    )


class IngestResult(BaseModel):
    """What an ingest call did. ``poses`` is filled for scans sent with ``wait=true``."""

    accepted: int
    rate_limited: int = Field(
        0, description="Messages of this call dropped over the session's rate limit (the last)."
    )
    dropped_total: int
    queue_depth: int
    poses: list[PosePublic | None] | None = None


# --- sessions ------------------------------------------------------------------------------


class InitialPoseIn(Strict):
    """The robot's base pose in the saved map's frame (m, rad), like ROS ``/initialpose``."""

    x: Finite
    y: Finite
    theta: Finite = 0.0


class LocalizationHandover(Strict):
    """Finish mapping: save the map under ``map_name``, go on localizing on it from the pose."""

    map_name: Name = Field(description="Name of the saved map (ROS YAML + PGM).")
    config: dict[str, Any] = Field(
        default_factory=dict, description='Localization overrides: {"localization": {...}}.'
    )
    sigma_xy: float = Field(
        0.1, gt=0, le=10, allow_inf_nan=False, description="Spread of the particles about the "
        "mapping pose, m.",
    )  # fmt: skip
    sigma_theta: float = Field(
        0.05, gt=0, le=3.2, allow_inf_nan=False, description="... and in heading, rad."
    )


class InitialPoseSet(InitialPoseIn):
    """A new pose estimate for a running localization session (RViz's "2D Pose Estimate")."""

    sigma_xy: float | None = Field(
        None,
        gt=0,
        le=100,
        strict=True,
        allow_inf_nan=False,
        description="Position std. dev., m (default: config).",
    )
    sigma_theta: float | None = Field(
        None,
        gt=0,
        le=10,
        strict=True,
        allow_inf_nan=False,
        description="Heading std. dev., rad (default: config).",
    )


class SessionCreate(Strict):
    """Start a session for one robot."""

    robot_id: RobotId
    mode: Literal["mapping", "localization"] = Field(
        "mapping",
        description="`mapping` (SLAM) or `localization` (Monte Carlo localization on `map_id`).",
    )
    config: dict[str, Any] = Field(
        default_factory=dict,
        description=(
            "Mapping: EngineConfig overrides (see `slam engine config`). Localization: "
            '`{"localization": {...}}` (LocalizationConfig: particles, update_min_d, ...).'
        ),
    )
    laser: LaserSpecIn | None = Field(
        None, description="Laser geometry; when absent the first scan defines it."
    )
    map_id: str | None = Field(
        None, max_length=64, description="Saved map to localize in (localization mode)."
    )
    initial_pose: InitialPoseIn | None = Field(
        None,
        description=(
            "Localization mode: the pose at the first scan (particles from a Gaussian about it); "
            "absent = global localization over the map's free cells."
        ),
    )
    seed: int = Field(0, ge=0, le=2**31 - 1)
    allow_concurrent: bool = Field(
        False,
        description=(
            "Mapping: start even when the robot already has a live mapping session (else 409 "
            "naming robot_id)."
        ),
    )


class StatsPublic(BaseModel):
    scans_received: int = 0
    scans_processed: int = 0
    scans_dropped: int = 0
    scans_rejected: int = 0
    odometry_received: int = 0
    imu_received: int = 0
    engine_errors: int = 0
    odometry_jumps: int = Field(0, description="Odometry steps ignored as jumps (no motion).")
    scans_rate_limited: int = Field(0, description="Scans dropped over max_scan_rate_hz.")
    odometry_rate_limited: int = Field(0, description="Odometry over max_odometry_rate_hz.")
    imu_rate_limited: int = Field(0, description="IMU samples over max_imu_rate_hz.")
    queue_depth: int = 0
    processing_lag_s: float = Field(0.0, description="Age of the oldest unprocessed message (s).")
    latency_p50_s: float | None = None
    latency_p99_s: float | None = None
    scans_per_s: float = 0.0


class SessionPublic(BaseModel):
    id: str
    robot_id: str
    mode: str
    status: str = Field(
        description=(
            "running; resumed once its engine was lost with its Ray node and runs again from "
            "the last checkpoint on another (backend ray); stopped"
        )
    )
    created_at: float
    job_id: str | None = None
    laser: LaserSpecIn | None = None
    stats: StatsPublic
    n_effective: float | None = None
    pose: PosePublic | None = None
    sensor_weights: dict[str, float | None] = Field(default_factory=dict)
    map_version: int = 0
    map_id: str | None = Field(None, description="The saved map of a localization session.")
    last_error: str | None = None
    checkpoint_at: float | None = None
    warnings: dict[str, str] = Field(
        default_factory=dict,
        description=(
            "Problems that are not fatal, by topic: `laser_model` when the scans show a "
            "no-return code below the declared range_max (those readings are mapped as walls); "
            "`memory` when the engine reached the session memory cap and shed particles; "
            "`localization` while a localization session's localizationScore has stayed below "
            "`localization.score_alarm` for `localization.score_alarm_s`."
        ),
    )
    node: str | None = Field(
        None, description="The Ray node that holds the session's engine (backend ray; else null)."
    )


class SessionsPublic(BaseModel):
    sessions: list[SessionPublic]


class CheckpointPublic(BaseModel):
    id: str
    robot_id: str
    mode: str
    created_at: float
    checkpoint_at: float | None
    live: bool


class CheckpointsPublic(BaseModel):
    checkpoints: list[CheckpointPublic]


# --- maps ----------------------------------------------------------------------------------


class MapCreate(Strict):
    """Save a session's current best map under a name."""

    session_id: str = Field(max_length=64)
    name: Name


class MapPublic(BaseModel):
    id: str
    name: str
    source_session: str | None
    source: str
    created_at: float
    resolution: float
    width: int
    height: int
    origin: list[float]
    trajectory_points: int
    files: dict[str, str]


class MapsPublic(BaseModel):
    maps: list[MapPublic]


# --- jobs ----------------------------------------------------------------------------------

Speed = (
    Literal["realtime", "max"]
    | Annotated[float, Field(gt=0, le=1000, strict=True, allow_inf_nan=False)]
)


class JobCreate(Strict):
    """Replay a log from the data folder (path relative to the logs folder)."""

    log: LogPath = Field(description="Log path relative to the logs folder.")
    ground_truth: LogPath | None = Field(
        None, description="Relations or TUM file relative to the logs folder."
    )
    relations_offset: Finite = Field(
        0.0, description="Seconds subtracted from relation stamps (FR079: 1211.40)."
    )
    relations_tolerance: Finite = Field(
        0.0, ge=0, le=10, description="Match relation ends to the nearest scan within this, s."
    )
    config: dict[str, Any] = Field(
        default_factory=dict,
        description='EngineConfig overrides; for localization {"localization": {...}}.',
    )
    speed: Speed = Field("max", description='"realtime", "max", or a time factor like 5.')
    seed: int = Field(0, ge=0, le=2**31 - 1)
    max_scans: int | None = Field(None, ge=1, description="Stop after this many scans.")
    mode: Literal["mapping", "localization"] = Field(
        "mapping",
        description=(
            "mapping: build a map (result: a new saved map); localization: localize on the "
            "saved map map_id (result: the trajectory and its localization scores)"
        ),
    )
    map_id: str | None = Field(None, description="The saved map a localization replay runs on.")
    initial_pose: InitialPoseIn | None = Field(
        None,
        description="Localization: the base pose at the first scan (map frame); none = global.",
    )


class JobResult(BaseModel):
    map_id: str | None = Field(
        None, description="The map the job built (mapping) or localized on (localization)."
    )
    trajectory: str | None = None
    metrics: dict[str, Any] | None = None
    localization: dict[str, float | int | None] | None = Field(
        None,
        description=(
            "Localization replays: scans, score_mean, score_min, score_p5, fraction_above_0_8, "
            "relocalizations (localizationScore over the log)"
        ),
    )


class JobPublic(BaseModel):
    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
    log: str
    speed: str
    created_at: float
    started_at: float | None = None
    finished_at: float | None = None
    progress: float = Field(0.0, description="Percent of scans replayed.")
    scans_total: int = 0
    scans_done: int = 0
    scans_per_s: float = 0.0
    eta_s: float | None = None
    session_id: str | None = None
    result: JobResult | None = None
    error: str | None = None


class JobsPublic(BaseModel):
    jobs: list[JobPublic]


# --- delivery orders -------------------------------------------------------------------


class OrderNodeIn(Strict):
    """A place in the map frame (m, rad)."""

    name: Name
    x: Finite
    y: Finite
    theta: OptionalFinite = None


class OrderCreate(Strict):
    robot_id: RobotId
    pickup: OrderNodeIn
    dropoff: OrderNodeIn
    tolerance_m: Finite = Field(0.5, gt=0, le=10, description="'Reached' radius around a node.")


class OrderNodePublic(BaseModel):
    name: str
    kind: Literal["pickup", "dropoff"]
    x: float
    y: float
    theta: float | None = None
    reached_at: float | None = None


class OrderPublic(BaseModel):
    id: str
    robot_id: str
    status: Literal["queued", "waiting", "to_pickup", "to_dropoff", "delivered", "cancelled"]
    created_at: float
    updated_at: float
    tolerance_m: float
    nodes: list[OrderNodePublic]
    last_node: str | None = None
    distance_to_next_m: float | None = None
    session_id: str | None = None


class OrdersPublic(BaseModel):
    orders: list[OrderPublic]


# --- misc ----------------------------------------------------------------------------------


class ConfigPublic(BaseModel):
    auth_required: bool
    viser_url: str | None
    version: str


class LogPublic(BaseModel):
    name: str
    size: int


class LogsPublic(BaseModel):
    logs: list[LogPublic]


class Problem(BaseModel):
    detail: str
    field: str | None = None


PROBLEM_DESCRIPTIONS = {
    400: "Bad data for this session or resource (`field` names it).",
    401: "Missing or unknown bearer token.",
    403: "This token's role or robot may not do this.",
    404: "Unknown id (`field` names it).",
    409: "Conflicts with the current state: a taken name, a timestamp going backwards, ...",
    413: "Body or upload too large.",
    429: "This robot token is at its session quota (`max_sessions_per_token`).",
    503: "Busy: the session limit is reached, or the session is stopping.",
}


def problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses=`` entries for the error statuses a route answers."""
    return {code: {"model": Problem, "description": PROBLEM_DESCRIPTIONS[code]} for code in codes}


def json_problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    """:func:`problems` for a route whose own answer is not JSON (its errors still are)."""
    content = {"application/json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
    return {code: {"description": PROBLEM_DESCRIPTIONS[code], "content": content} for code in codes}
