"""Server settings: one pydantic-settings class, every field overridable by a ``SLAM_`` variable.

Lists and maps accept JSON (``SLAM_VIEWER_TOKENS='["a","b"]'``) or a comma-separated string
(``SLAM_VIEWER_TOKENS=a,b``; ``SLAM_ROBOT_TOKENS=robot-1=tok1,robot-2=tok2``).
"""

from __future__ import annotations

import ipaddress
import json
import os
import socket
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MIB = 1024 * 1024


def _split_list(value: Any) -> Any:
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("["):
            return json.loads(text)
        return [item.strip() for item in text.split(",") if item.strip()]
    return value


def _split_map(value: Any) -> Any:
    if isinstance(value, str):
        text = value.strip()
        if text.startswith("{"):
            return json.loads(text)
        pairs = [item.strip() for item in text.split(",") if item.strip()]
        result = {}
        for pair in pairs:
            robot_id, sep, token = pair.partition("=")
            if not sep or not robot_id.strip() or not token.strip():
                raise ValueError("robot tokens must look like robot-id=token,robot-id=token")
            result[robot_id.strip()] = token.strip()
        return result
    return value


def _check_token(token: str) -> None:
    # A blank token would match "Bearer " with nothing after it; one with surrounding spaces
    # could never match, since the header value is stripped.
    if not token.strip():
        raise ValueError("tokens must not be blank")
    if token != token.strip():
        raise ValueError("tokens must not start or end with whitespace")


class Settings(BaseSettings):
    """Everything the server reads from the environment (prefix ``SLAM_``), with defaults."""

    model_config = SettingsConfigDict(env_prefix="SLAM_", extra="ignore")

    host: str = Field("127.0.0.1", description="Bind address. Non-loopback requires tokens.")
    port: int = Field(8000, ge=0, le=65535, description="HTTP port (0 = any free port).")
    data_dir: Path = Field(
        Path("data"), description="Maps, jobs, checkpoints and the SQLite index."
    )
    database_url: str | None = Field(
        None,
        description=(
            "Index database shared by several API servers: postgresql://user:pass@host:5432/db "
            "(psycopg 3; migrated to the newest schema at startup). None = the embedded SQLite "
            "file <data_dir>/index.sqlite. Servers that share one must share data_dir too."
        ),
    )
    server_id: str | None = Field(
        None,
        description=(
            "This server's name in the shared index's robot ownership table, unique among the "
            "servers (default: hostname:port). Keep it stable across restarts to take back its "
            "robots at once."
        ),
    )
    ownership_lease_s: float = Field(
        30.0,
        ge=1,
        le=3600,
        description=(
            "Seconds a server's claim on a robot lasts without renewal (renewed every third of "
            "it); a dead server's robots are free again after this."
        ),
    )
    logs_dir: Path | None = Field(
        None, description="Folder of replayable logs (default: <data_dir>/logs)."
    )
    viewer_tokens: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Bearer tokens of role viewer (read and stream)."
    )
    operator_tokens: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Bearer tokens of role operator (everything)."
    )
    robot_tokens: Annotated[dict[str, str], NoDecode] = Field(
        default_factory=dict,
        description="robot id -> token; a robot may only ingest into its own sessions.",
    )
    body_limit_bytes: int = Field(2 * MIB, ge=1024, description="Largest JSON request body.")
    upload_limit_bytes: int = Field(
        256 * MIB, ge=1024, description="Largest upload (log files, imported maps)."
    )
    max_import_cells: int = Field(
        25_000_000,
        ge=1,
        description="Largest imported map image, in cells (pixels); checked before decoding.",
    )
    log_limit_bytes: int = Field(
        2048 * MIB,
        ge=1024,
        description="Largest decompressed log a job reads (a gzip upload past it is refused, 413).",
    )
    log_line_limit_bytes: int = Field(
        MIB, ge=1024, description="Longest line of a log (a longer one fails it, naming the line)."
    )
    queue_size: int = Field(
        32, ge=1, le=100_000, description="Unprocessed scans a session queues before dropping."
    )
    max_sessions: int = Field(64, ge=1, description="Live sessions at most (jobs included).")
    max_scan_rate_hz: float | None = Field(
        100.0,
        gt=0,
        description=(
            "Scans per second a live session takes (2-D LiDARs scan at 5-50 Hz), in bursts of "
            "up to rate_burst_s at that rate; more are dropped unparsed and counted "
            "(scans_rate_limited). None = no limit. Replay jobs are not limited."
        ),
    )
    max_odometry_rate_hz: float | None = Field(
        1000.0, gt=0, description="Odometry messages per second a live session takes (as above)."
    )
    max_imu_rate_hz: float | None = Field(
        2000.0, gt=0, description="IMU samples per second a live session takes (as above)."
    )
    rate_burst_s: float = Field(
        5.0,
        gt=0,
        le=3600,
        description="Seconds of messages at the rate limit a session may send at once (s).",
    )
    max_time_jump_s: float | None = Field(
        60.0,
        gt=0,
        description=(
            "Live ingest: a timestamp (s) may run ahead of the session's newest accepted stamp by "
            "at most this plus the wall time since that stamp arrived; further is refused (422). "
            "None = no bound. Replay jobs are not bound (logs have gaps)."
        ),
    )
    defer_filter_updates: bool = Field(
        True,
        description=(
            "Live mapping sessions answer a scan that triggers a filter update with its tracked "
            "pose at once, then run the update before the session's next message, or beside "
            "its next scans with background_filter_updates (the reply "
            "has updated false and filter_update_pending true). False = the reply waits for "
            "the update and carries its pose. Replay jobs never defer."
        ),
    )
    background_filter_updates: bool = Field(
        True,
        description=(
            "With defer_filter_updates: a deferred update runs in a thread of its own while the "
            "session tracks its next scans against the best map as it was before the update; "
            "they are corrected by the update's correction when it lands. False = the update "
            "runs before the session's next message. Not with loop closure."
        ),
    )
    filter_update_nice: int = Field(
        10,
        ge=0,
        le=19,
        description=(
            "CPU priority offset (Linux nice) of background filter updates: > 0 lets the "
            "tracking replies preempt the updates on a busy CPU (0 = normal priority; a "
            "lowered update thread preempted while it holds the GIL stalls the server)"
        ),
    )
    max_sessions_per_token: int | None = Field(
        4,
        ge=1,
        description=(
            "Live sessions one robot token may hold (429 beyond; None = no quota). Operators are "
            "bounded by max_sessions only."
        ),
    )
    session_idle_timeout_s: float = Field(
        600.0,
        ge=0,
        description=(
            "A live session without sensor input for this long (s) is checkpointed and stopped; "
            "it can be resumed (0 = never). Replay jobs are exempt."
        ),
    )
    job_retention_days: float = Field(
        7.0,
        ge=0,
        description=(
            "Finished jobs' files (trajectory, uploaded log) older than this (days) are deleted; "
            "the job record stays (0 = keep by age)."
        ),
    )
    job_retention_count: int | None = Field(
        100,
        ge=0,
        description="Finished jobs that keep their files, newest first (None = any number).",
    )
    max_concurrent_jobs: int = Field(1, ge=1, description="Replay jobs that run at once.")
    stream_map_hz: float = Field(2.0, gt=0, le=30, description="Map delta rate per viewer.")
    stream_pose_hz: float = Field(20.0, gt=0, le=100, description="Pose rate per viewer.")
    stream_scene_hz: float = Field(5.0, gt=0, le=30, description="Particles/trajectory rate.")
    stream_status_hz: float = Field(1.0, gt=0, le=10, description="Status rate per viewer.")
    stream_max_particles: int = Field(300, ge=0, description="Particles sent per scene message.")
    stream_max_trajectory: int = Field(5000, ge=2, description="Trajectory points per scene.")
    checkpoint_interval_s: float = Field(
        60.0, ge=0, description="Seconds between session checkpoints (0 = never)."
    )
    session_memory_mb: float | None = Field(
        300.0,
        gt=0,
        description=(
            "Map memory (MiB) a mapping session may hold; at the cap it halves its particles "
            "and says so in its status warnings (None = no cap)."
        ),
    )
    default_particles: int | None = Field(
        None, ge=1, description="Particle count for sessions that do not set one (None = engine)."
    )
    order_dwell_s: float = Field(
        5.0, ge=0, le=3600, description="Seconds a robot waits at a pick or drop node."
    )
    min_localization_score: float = Field(
        0.2,
        ge=0,
        le=1,
        description="A robot whose localizationScore falls below this pauses its order.",
    )
    viser_enabled: bool = Field(True, description="Run the viser 3-D view beside the API.")
    viser_port: int = Field(8081, ge=0, le=65535, description="Port of the viser 3-D view.")
    foxglove_port: int | None = Field(
        None,
        ge=0,
        le=65535,
        description=(
            "Port of the Foxglove live view on 127.0.0.1 (foxglove.websocket.v1; 0 = any free "
            "port; None = off). Refused while tokens are set: that server cannot check them."
        ),
    )
    warmup: bool = Field(True, description="Compile the numba kernels at startup (/readyz).")
    backend: Literal["inprocess", "ray"] = Field(
        "inprocess",
        description=(
            "Where live sessions' engines run: inprocess (worker threads of this server) or ray "
            "(one Ray actor per session on the cluster at ray_address). Replay jobs always run "
            "in process."
        ),
    )
    ray_address: str | None = Field(
        None,
        description=(
            "Address of the Ray cluster (host:port of its head's GCS, or auto); required with "
            "backend ray. Its nodes must share data_dir (checkpoints) with this server."
        ),
    )
    ray_namespace: str = Field("slam", min_length=1, description="Ray namespace of the actors.")
    ray_session_cpus: float = Field(
        0.5,
        gt=0,
        le=64,
        description=(
            "CPUs (Ray's logical units) a session's actor holds on its node: a robot at 10 Hz "
            "needs a fraction of a core, and a node must keep room for sessions resumed there."
        ),
    )
    ray_call_timeout_s: float = Field(
        60.0,
        gt=0,
        description=(
            "Seconds an engine call may wait for its actor before the session takes the actor "
            "for lost and resumes on another node (long enough for a first JIT compile)."
        ),
    )
    ray_start_timeout_s: float = Field(
        120.0, gt=0, description="Seconds a new session actor may take to start on a node."
    )

    @field_validator("database_url", mode="before")
    @classmethod
    def _blank_is_none(cls, url: Any) -> Any:
        return None if isinstance(url, str) and not url.strip() else url  # compose's ${X:-}

    @field_validator("database_url")
    @classmethod
    def _check_database_url(cls, url: str | None) -> str | None:
        if url is not None and not url.startswith(("postgresql://", "postgresql+psycopg://",
                                                   "sqlite://")):  # fmt: skip
            raise ValueError("database_url must start with postgresql:// (or sqlite://)")
        return url

    @field_validator("viewer_tokens", "operator_tokens", mode="before")
    @classmethod
    def _parse_list(cls, value: Any) -> Any:
        return _split_list(value)

    @field_validator("robot_tokens", mode="before")
    @classmethod
    def _parse_map(cls, value: Any) -> Any:
        return _split_map(value)

    @field_validator("viewer_tokens", "operator_tokens")
    @classmethod
    def _check_tokens(cls, tokens: list[str]) -> list[str]:
        for token in tokens:
            _check_token(token)
        return tokens

    @field_validator("robot_tokens")
    @classmethod
    def _check_robot_tokens(cls, tokens: dict[str, str]) -> dict[str, str]:
        for robot_id, token in tokens.items():
            if not robot_id.strip():
                raise ValueError("robot tokens need a robot id")
            _check_token(token)
        return tokens

    @model_validator(mode="after")
    def _ray_needs_an_address(self) -> Settings:
        if self.backend == "ray" and not (self.ray_address or "").strip():
            raise ValueError("backend ray needs ray_address (SLAM_RAY_ADDRESS=host:port)")
        return self

    @property
    def auth_required(self) -> bool:
        return bool(self.viewer_tokens or self.operator_tokens or self.robot_tokens)

    @property
    def resolved_logs_dir(self) -> Path:
        return (self.logs_dir or self.data_dir / "logs").resolve()

    @property
    def resolved_server_id(self) -> str:
        """``server_id``, else ``hostname:port`` (``hostname:pid-N`` for port 0: any free one)."""
        if self.server_id:
            return self.server_id
        return f"{socket.gethostname()}:{self.port or f'pid-{os.getpid()}'}"

    def is_loopback(self) -> bool:
        if self.host in ("localhost", "localhost.localdomain"):
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    def check_safe_to_bind(self) -> None:
        """Raise ``ValueError`` when binding a non-loopback address without any token."""
        if not self.is_loopback() and not self.auth_required:
            raise ValueError(
                f"refusing to serve on {self.host} without tokens: set SLAM_OPERATOR_TOKENS "
                "(and SLAM_VIEWER_TOKENS / SLAM_ROBOT_TOKENS), or bind 127.0.0.1"
            )
        if self.foxglove_port is not None and self.auth_required:
            raise ValueError(
                "refusing to start the Foxglove view with tokens set: its WebSocket server "
                "(foxglove-sdk) cannot check the viewer token; unset SLAM_FOXGLOVE_PORT"
            )
