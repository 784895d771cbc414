"""Configuration of the motion front-end (fusion stage in front of the particle filter).

One pydantic model per section; every field says its unit and its limits. ``FusionConfig.mode``
picks the front-end that :func:`slamcore.fusion.make_frontend` builds:

- ``raw``: wheel odometry only, SE(2)-interpolated to scan time.
- ``ekf``: EKF over ``[x, y, theta, v, omega]`` of odometry and IMU (Li, Xu & Su, eqs. 7-14).
- ``heading_threshold``: odometry position with the heading fused by the theta_0 rule of the
  multi-sensor fusion RBPF paper (IMU heading when the two differ by more than theta_0, a
  weighted average otherwise).
- ``icp``: scan-to-scan ICP odometry, no wheel odometry needed.
- ``icp_imu``: ICP odometry with the IMU yaw rate as the rotation prior and heading source.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "FusionMode",
    "EkfConfig",
    "HeadingThresholdConfig",
    "TimeAlignmentConfig",
    "ExtrinsicsConfig",
    "IcpConfig",
    "SlipConfig",
    "AdaptiveWeightsConfig",
    "FusionConfig",
]

FusionMode = Literal["raw", "ekf", "heading_threshold", "icp", "icp_imu"]

_DEG = math.pi / 180.0


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class EkfConfig(_Section):
    """EKF of wheel odometry and IMU, state ``[x, y, theta, v, omega]``.

    Process noise is a random walk on the velocities (white acceleration): over ``dt`` the
    velocity variances grow by ``accel_noise**2 * dt`` and ``yaw_accel_noise**2 * dt``.
    """

    accel_noise: float = Field(0.5, gt=0, description="linear acceleration noise, m/s^2/sqrt(Hz)")
    yaw_accel_noise: float = Field(
        1.0, gt=0, description="angular acceleration noise, rad/s^2/sqrt(Hz)"
    )
    pose_process_noise: float = Field(
        1e-4, ge=0, description="extra position/heading noise per second of prediction, m^2/s"
    )
    odom_velocity_sigma: float = Field(0.05, gt=0, description="odometry forward speed sigma, m/s")
    odom_yaw_rate_sigma: float = Field(0.05, gt=0, description="odometry yaw rate sigma, rad/s")
    odom_translation_sigma: float = Field(
        0.01, gt=0, description="odometry pose-increment translation sigma per message, m"
    )
    odom_rotation_sigma: float = Field(
        0.5 * _DEG, gt=0, description="odometry pose-increment heading sigma per message, rad"
    )
    imu_yaw_rate_sigma: float = Field(0.01, gt=0, description="gyro yaw-rate sigma, rad/s")
    imu_yaw_sigma: float = Field(1.0 * _DEG, gt=0, description="IMU absolute yaw sigma, rad")
    use_imu_yaw: bool = Field(True, description="fuse the IMU's absolute yaw when it has one")
    gyro_bias_estimation: bool = Field(
        True, description="estimate the gyro bias while the wheels report standing still"
    )
    icp_bias_gain: float = Field(
        0.01,
        ge=0,
        le=1,
        description="share of each slow-turning scan interval's gyro-vs-ICP rate difference "
        "that moves the gyro bias estimate (0 = off)",
    )
    initial_pose_sigma: float = Field(1e-3, gt=0, description="initial x, y sigma, m")
    initial_heading_sigma: float = Field(1e-3, gt=0, description="initial heading sigma, rad")
    initial_velocity_sigma: float = Field(0.1, gt=0, description="initial v (m/s) and omega sigma")


class HeadingThresholdConfig(_Section):
    """Threshold heading fusion (multi-sensor fusion RBPF paper, section 3.1).

    The IMU heading is integrated from the gyro (or taken from the IMU's yaw). When the heading
    increments of IMU and odometry differ by more than ``theta_0`` the IMU heading is used,
    otherwise ``imu_weight * imu + (1 - imu_weight) * odometry``.
    """

    theta_0: float = Field(2.0 * _DEG, gt=0, description="heading disagreement threshold, rad")
    imu_weight: float = Field(0.7, ge=0, le=1, description="IMU share of the weighted average")


class TimeAlignmentConfig(_Section):
    """Time alignment of asynchronous sensors (multi-sensor fusion system paper, section 2.1).

    A message's time on the common clock is ``t_msg + clock_offset - transport_delay``.
    """

    odom_clock_offset_s: float = Field(0.0, description="added to odometry stamps, s")
    imu_clock_offset_s: float = Field(0.0, description="added to IMU stamps, s")
    laser_clock_offset_s: float = Field(0.0, description="added to scan stamps, s")
    odom_delay_s: float = Field(0.0, ge=0, description="odometry transport delay, s")
    imu_delay_s: float = Field(0.0, ge=0, description="IMU transport delay, s")
    laser_delay_s: float = Field(0.0, ge=0, description="laser transport delay, s")
    out_of_order_window_s: float = Field(
        0.5, ge=0, description="accept messages up to this much older than the newest, s"
    )
    max_extrapolation_s: float = Field(
        0.2, ge=0, description="a scan at most this far past the newest motion data is extrapolated"
    )
    max_gap_s: float = Field(
        1.0, gt=0, description="a gap longer than this between messages marks a sensor dropout, s"
    )
    buffer_s: float = Field(30.0, gt=0, description="history kept for interpolation, s")


class ExtrinsicsConfig(_Section):
    """Spatial registration (multi-sensor fusion system paper, sections 2.2-2.3).

    The laser mount comes from ``LaserSpec.mount``; ``laser_mount`` overrides it when set.
    """

    laser_mount: tuple[float, float, float] | None = Field(
        None, description="laser (x m, y m, yaw rad) on the base; None = LaserSpec.mount"
    )
    imu_yaw_offset: float = Field(
        0.0,
        description="IMU yaw relative to the base, rad; subtracted from IMU yaw readings (the "
        "IMU heading frame is also aligned to the odometry frame at its first yaw sample)",
    )
    online_estimation: bool = Field(
        False, description="refine the laser mount online from odometry vs scan-match increments"
    )
    min_rotation: float = Field(
        2.0 * _DEG, gt=0, description="smallest increment rotation used by the estimator, rad"
    )
    min_samples: int = Field(20, ge=3, description="increment pairs before an estimate is used")
    max_samples: int = Field(2000, ge=10, description="increment pairs kept (sliding window)")


class IcpConfig(_Section):
    """Point-to-point ICP with the closed-form SVD step (system paper, eqs. 2-1 to 2-3)."""

    max_iterations: int = Field(40, ge=1, description="iteration limit")
    max_correspondence_distance: float = Field(
        0.5, gt=0, description="pairs farther apart than this are outliers, m"
    )
    final_correspondence_distance: float = Field(
        0.15, gt=0, description="outlier distance the gate shrinks to as ICP converges, m"
    )
    translation_tolerance: float = Field(2e-5, gt=0, description="convergence on |dt|, m")
    rotation_tolerance: float = Field(2e-5, gt=0, description="convergence on |dR| angle, rad")
    min_points: int = Field(20, ge=3, description="fewer matched points than this fails, count")
    match_surface: bool = Field(
        True,
        description="match to the closest point on the target's scan polyline, not its samples",
    )
    source_points: int = Field(
        500, ge=0, description="ICP source points: every k-th valid return, at most this many"
    )
    target_points: int = Field(
        0,
        ge=0,
        description=(
            "ICP target (the scan kept for the next match): every k-th valid return, at most "
            "this many; 0 keeps all"
        ),
    )
    grid_cell: float = Field(0.25, gt=0, description="nearest-neighbour hash cell edge, m")
    feature_initial_guess: bool = Field(
        False, description="seed ICP from matched corner features when motion prior is missing"
    )
    min_valid_ratio: float = Field(
        0.1, ge=0, le=1, description="scans with a lower share of valid returns are not matched"
    )


class SlipConfig(_Section):
    """Wheel slip detection: ICP against wheel odometry over one scan interval."""

    enabled: bool = Field(True, description="run ICP to cross-check odometry in non-ICP modes")
    translation_threshold: float = Field(
        0.02, gt=0, description="disagreement in translation that flags slip, m per scan"
    )
    relative_threshold: float = Field(
        0.2, ge=0, description="... or this share of the odometry translation, whichever is larger"
    )
    rotation_threshold: float = Field(
        1.5 * _DEG, gt=0, description="disagreement in heading that flags slip, rad per scan"
    )
    max_icp_rmse: float = Field(
        0.05, gt=0, description="ICP results with a larger inlier RMSE are not trusted, m"
    )
    correct_with_icp: bool = Field(
        True, description="replace the odometry increment by the ICP one while slip is flagged"
    )


class AdaptiveWeightsConfig(_Section):
    """Adaptive sensor weights from innovations (system paper, adaptive weighting).

    Each source keeps a smoothed innovation ``e`` normalised by its tolerance (odometry: the slip
    thresholds; IMU: ``imu_rate_tolerance``; LiDAR: the valid-return share); its weight is
    ``1 / (1 + (e / innovation_scale)**2)`` clipped to ``[min_weight, 1]``.
    """

    enabled: bool = Field(True, description="adapt weights; False keeps every weight at 1")
    time_constant_s: float = Field(
        1.0, gt=0, description="smoothing time constant of the innovation average, s"
    )
    innovation_scale: float = Field(
        1.0, gt=0, description="smoothed innovation (1 = at the source's tolerance) giving 0.5"
    )
    imu_rate_tolerance: float = Field(
        0.15, gt=0, description="gyro vs odometry/ICP yaw-rate disagreement tolerance, rad/s"
    )
    min_weight: float = Field(0.05, ge=0, le=1, description="a weight never goes below this")
    lidar_min_valid_ratio: float = Field(
        0.3, ge=0, le=1, description="LiDAR weight drops towards 0 below this valid-return share"
    )
    gyro_saturation: float = Field(
        5.0, gt=0, description="|gyro_z| at or above this counts as saturated, rad/s"
    )


class FusionConfig(_Section):
    """The fusion stage: which front-end and the parameters of all of them."""

    mode: FusionMode = Field(
        "raw", description="front-end: raw, ekf, heading_threshold, icp, icp_imu"
    )
    ekf: EkfConfig = Field(default_factory=EkfConfig)
    heading: HeadingThresholdConfig = Field(default_factory=HeadingThresholdConfig)
    time: TimeAlignmentConfig = Field(default_factory=TimeAlignmentConfig)
    extrinsics: ExtrinsicsConfig = Field(default_factory=ExtrinsicsConfig)
    icp: IcpConfig = Field(default_factory=IcpConfig)
    slip: SlipConfig = Field(default_factory=SlipConfig)
    weights: AdaptiveWeightsConfig = Field(default_factory=AdaptiveWeightsConfig)
