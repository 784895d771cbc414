"""Settings of the loop-closure back end: one pydantic model, a unit and limits on every field.

``LoopClosureConfig`` imports nothing from the engine, so the engine can embed it as a section
of its own config (``EngineConfig.loop_closure``) or build it alone.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["LoopClosureConfig"]


class LoopClosureConfig(BaseModel):
    """Submaps, candidate search, match verification, odometry edges and the solver."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    # -- submaps (Hess et al. 2016, section IV) -------------------------------------------------
    resolution: float = Field(0.05, ge=0.01, le=0.5, description="submap grid cell size, m")
    submap_nodes: int = Field(
        15, ge=2, le=1000, description="finish a submap after this many nodes"
    )
    submap_travel: float = Field(
        4.0, gt=0, le=100, description="... or after the robot travelled this far in it, m"
    )
    max_range: float = Field(
        12.0, gt=0.5, le=100, description="scan points farther than this are dropped, m"
    )
    likelihood_sigma: float = Field(
        0.10, ge=0.01, le=1.0, description="std of the likelihood field exp(-d^2 / 2 sigma^2), m"
    )
    scan_voxel: float = Field(
        0.10, ge=0.0, le=1.0, description="voxel size for the matched scan's points (0 = all), m"
    )

    # -- candidates ------------------------------------------------------------------------------
    search_every: int = Field(1, ge=1, le=1000, description="search closures every n-th node")
    min_node_gap: int = Field(
        30, ge=1, le=100000, description="a submap's last node must be this many nodes older"
    )
    min_travel_gap: float = Field(
        15.0,
        ge=0,
        le=10000,
        description="... and this much travel (m) older: recent submaps are not loops",
    )
    search_radius: float = Field(
        3.0, ge=0, le=100, description="submap centres within this much more than the drift, m"
    )
    drift_per_metre: float = Field(
        0.02, ge=0, le=1, description="translation drift std per metre since the last closure"
    )
    heading_drift_per_metre: float = Field(
        0.002, ge=0, le=1, description="heading drift std per metre since the last closure, rad/m"
    )
    gate_sigmas: float = Field(
        3.0, gt=0, le=10, description="candidate radius and search window span this many stds"
    )
    max_search_radius: float = Field(25.0, gt=0, le=1000, description="cap on the radius, m")
    max_candidates: int = Field(
        3, ge=1, le=100, description="submaps tried per node, nearest first"
    )

    # -- matching (Hess et al. 2016, section V) --------------------------------------------------
    linear_window: float = Field(3.0, gt=0, le=50, description="smallest search half-width, m")
    max_linear_window: float = Field(
        8.0, gt=0, le=50, description="largest half-width as the drift grows, m"
    )
    angular_window: float = Field(
        math.radians(30.0), ge=0, le=math.pi, description="largest rotation half-width, rad"
    )
    min_angular_window: float = Field(
        math.radians(5.0), ge=0, le=math.pi, description="smallest rotation half-width, rad"
    )
    levels: int = Field(7, ge=1, le=12, description="branch-and-bound precomputation levels")
    min_score: float = Field(0.55, gt=0, lt=1, description="smallest mean likelihood accepted")
    max_ambiguity: float = Field(
        0.85,
        gt=0,
        le=1,
        description="reject when the best distinct second peak scores above this fraction",
    )
    weak_axis_closures: bool = Field(
        False,
        description=(
            "an ambiguous match whose second peak is the scan slid along a corridor still "
            "closes the loop across it and in heading, with no information along it (off: on "
            "Intel it let wrong closures in, docs/loop_closure.md)"
        ),
    )
    weak_axis_max_turn: float = Field(
        math.radians(2.0),
        ge=0,
        le=math.pi,
        description="... when the second peak turns at most this much from the best, rad",
    )
    weak_axis_max_ratio: float = Field(
        0.1,
        gt=0,
        le=1,
        description=(
            "... and the match's translation information is degenerate: smallest over largest "
            "eigenvalue at most this"
        ),
    )
    weak_axis_max_angle: float = Field(
        math.radians(20.0),
        ge=0,
        le=math.pi / 2,
        description="... along its weakest direction, within this angle, rad",
    )
    weak_axis_min_inliers: float = Field(
        0.7, ge=0, le=1, description="... and at least this share of points lies on a wall"
    )
    ambiguity_exclusion: float = Field(
        1.0, gt=0, le=20, description="a second peak is distinct beyond this distance, m"
    )
    min_overlap: float = Field(
        0.5, gt=0, le=1, description="share of the scan's points that must land in observed cells"
    )
    min_initial_overlap: float = Field(
        0.4,
        ge=0,
        le=1,
        description=(
            "... and that already do at the node's estimate shifted by up to one drift std "
            "(else the pair is skipped: the search would slide the scan along a corridor)"
        ),
    )
    min_inlier_fraction: float = Field(
        0.5, ge=0, le=1, description="share of points within 3 sigma of a wall at the match"
    )
    max_see_through: float = Field(
        0.05, ge=0, le=1, description="share of beams allowed to cross a submap wall at the match"
    )
    gate_chi2: float = Field(
        11.34,
        gt=0,
        le=1000,
        description="Mahalanobis gate on a closure's correction against the drift (3 dof, 99 %)",
    )
    pairwise_confirmation: bool = Field(
        True, description="accept a closure only once another closure agrees with it"
    )
    pairwise_window: int = Field(
        60, ge=1, le=100000, description="closures this many nodes apart may confirm, nodes"
    )
    point_sigma: float = Field(
        0.05, gt=0, le=1, description="std of a point-to-wall distance, for the information, m"
    )
    independent_points: int = Field(
        10, ge=1, le=100000, description="points counted as independent in the information"
    )
    stack_cache_size: int = Field(
        4, ge=0, le=1000, description="precomputation stacks kept for reuse, submaps"
    )

    # -- odometry edges (used when add_node gets no information) ---------------------------------
    odometry_sigma_xy: float = Field(0.02, gt=0, le=10, description="translation std per edge, m")
    odometry_sigma_xy_per_metre: float = Field(
        0.05, ge=0, le=10, description="... plus this much per metre of motion"
    )
    odometry_sigma_theta: float = Field(0.01, gt=0, le=3.2, description="heading std per edge, rad")
    odometry_sigma_theta_per_radian: float = Field(
        0.05, ge=0, le=10, description="... plus this much per radian turned"
    )

    # -- solver ----------------------------------------------------------------------------------
    robust: Literal["dcs", "huber", "none"] = Field(
        "dcs", description="robust kernel on loop edges (odometry edges are plain)"
    )
    dcs_phi: float = Field(
        1.0, gt=0, le=1e6, description="Dynamic Covariance Scaling Phi, chi2 units (Agarwal 2013)"
    )
    huber_delta: float = Field(2.0, gt=0, le=1000, description="Huber threshold on sqrt(chi2)")
    max_iterations: int = Field(30, ge=1, le=1000, description="Levenberg-Marquardt iterations")
    closures_per_optimization: int = Field(
        2, ge=1, le=1000, description="new accepted closures before an optimization is due"
    )

    @model_validator(mode="after")
    def _windows_ordered(self) -> LoopClosureConfig:
        if self.max_linear_window < self.linear_window:
            raise ValueError("max_linear_window must be >= linear_window")
        if self.angular_window < self.min_angular_window:
            raise ValueError("angular_window must be >= min_angular_window")
        return self
