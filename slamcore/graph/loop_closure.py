"""The loop closer: nodes, submaps, closure search and verification, and graph optimization.

The engine calls :meth:`LoopCloser.add_node` after each filter update with the best particle's
pose and the scan's points in the base frame. Each call

1. adds the node and the odometry edge from the previous node (the increment of the poses the
   engine gave, so the graph never depends on the engine's map frame);
2. inserts the scan into the growing submap, finished after ``submap_nodes`` nodes or
   ``submap_travel`` metres (Hess et al. 2016, section IV);
3. searches closures against finished, old submaps whose centre lies within a radius that grows
   with the drift accumulated since the last applied correction; each candidate is matched by
   branch and bound (section V) and verified: score, ambiguity of the second peak, inliers, a
   Mahalanobis gate on the correction and, optionally, pairwise agreement with another closure
   (:mod:`slamcore.graph.verification`).

When ``optimization_due``, the engine takes a :meth:`snapshot` (cheap copies), optimizes it in
any thread with :func:`~slamcore.graph.correction.optimize_snapshot`, and later, in its own
thread between two ``add_node`` calls, calls :meth:`apply` with the correction while it moves
its particles by the same correction. ``add_node`` never waits for an optimization.
"""

from __future__ import annotations

import numpy as np

from slamcore.geometry import between, compose
from slamcore.graph.config import LoopClosureConfig
from slamcore.graph.correction import Correction, GraphSnapshot, optimize_snapshot
from slamcore.graph.correlative import CorrelativeMatcher
from slamcore.graph.pose_graph import PoseGraph
from slamcore.graph.search import ClosureSearch, SearchReport, matcher_from_config
from slamcore.graph.state import (
    builder_from_state,
    builder_state,
    closures_from_state,
    closures_state,
    submap_from_state,
    submap_state,
)
from slamcore.graph.submap import Submap, SubmapBuilder, voxel_filter
from slamcore.graph.verification import (
    Closure,
    drift_covariance,
    mahalanobis2,
    pairwise_loop_error,
    without_axis,
)

__all__ = ["LoopCloser", "odometry_information"]

_STATE_VERSION = 1


def odometry_information(increment: np.ndarray, config: LoopClosureConfig) -> np.ndarray:
    """Default information (3, 3) of an odometry increment (3,): diagonal, growing with motion."""
    distance = float(np.hypot(increment[0], increment[1]))
    sigma_xy = config.odometry_sigma_xy + config.odometry_sigma_xy_per_metre * distance
    sigma_theta = config.odometry_sigma_theta + config.odometry_sigma_theta_per_radian * abs(
        float(increment[2])
    )
    return np.diag([sigma_xy**-2, sigma_xy**-2, sigma_theta**-2])


class LoopCloser:
    """Pose graph with submaps and loop-closure search for a 2-D LiDAR SLAM front end.

    Parameters
    ----------
    config : settings (defaults: :class:`LoopClosureConfig`).
    matcher : the scan-to-submap matcher (default: :func:`matcher_from_config`).
    """

    def __init__(
        self, config: LoopClosureConfig | None = None, matcher: CorrelativeMatcher | None = None
    ) -> None:
        self.config = config or LoopClosureConfig()
        self._closure_search = ClosureSearch(
            self.config, matcher or matcher_from_config(self.config)
        )
        self.graph = PoseGraph()
        self._timestamps: list[float] = []
        self._odometer: list[float] = []  # travel (m) from the first node to each node
        self._last_input_pose: np.ndarray | None = None
        self._submaps: list[Submap] = []
        self._builder: SubmapBuilder | None = None
        self._closures: list[Closure] = []
        self._loop_edges: list[int] = []
        self._pending: list[Closure] = []
        self._corrected_odometer = 0.0  # odometer at the newest node a correction fixed
        self._closures_in_snapshot = 0
        self._generation = 0
        self.last_search: SearchReport | None = None

    # -- the engine's calls ----------------------------------------------------------------------

    def add_node(
        self,
        timestamp: float,
        pose: np.ndarray,
        points: np.ndarray,
        odometry_information: np.ndarray | None = None,
    ) -> int:
        """Add a node at ``pose`` (3,) with its scan ``points`` (m, 2, base frame); return its id.

        ``odometry_information`` (3, 3) is the information of the motion from the previous node
        (translation in the new node's frame); ``None`` uses the config's odometry model.
        Non-finite points are dropped; an empty scan adds a node that is never matched.
        """
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be 3 finite numbers, got {pose!r}")
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        points = points[np.all(np.isfinite(points), axis=1)]
        points = points[np.hypot(points[:, 0], points[:, 1]) <= self.config.max_range]
        # 1. node and odometry edge
        if self._last_input_pose is None:
            node = self.graph.add_node(pose)
            self._odometer.append(0.0)
        else:
            increment = between(self._last_input_pose, pose)
            previous = self.graph.n_nodes - 1
            node = self.graph.add_node(compose(self.graph.pose(previous), increment))
            info = self._odometry_information(increment, odometry_information)
            self.graph.add_edge(previous, node, increment, info)
            self._odometer.append(self._odometer[-1] + float(np.hypot(*increment[:2])))
        self._timestamps.append(float(timestamp))
        self._last_input_pose = pose.copy()
        node_pose = self.graph.pose(node)
        # 2. submap
        if self._builder is None:
            self._builder = SubmapBuilder(
                len(self._submaps), node, node_pose, self.config.resolution
            )
        self._builder.insert(node, node_pose, points)
        builder = self._builder
        if (
            builder.n_nodes >= self.config.submap_nodes
            or builder.travel_m >= self.config.submap_travel
        ):
            self._submaps.append(builder.finish())
            self._builder = None
        # 3. closures
        if node % self.config.search_every == 0 and points.shape[0] > 0:
            self.last_search = self._search(node, voxel_filter(points, self.config.scan_voxel))
        return node

    @property
    def optimization_due(self) -> bool:
        """Whether enough closures were accepted since the last snapshot to optimize."""
        new = len(self._closures) - self._closures_in_snapshot
        return new >= self.config.closures_per_optimization

    def snapshot(self) -> GraphSnapshot:
        """Copies of the graph and solver settings, for :func:`optimize_snapshot` in any thread."""
        self._closures_in_snapshot = len(self._closures)
        robust = None if self.config.robust == "none" else self.config.robust
        parameter = self.config.huber_delta if robust == "huber" else self.config.dcs_phi
        return GraphSnapshot(
            graph=self.graph.copy(),
            loop_edges=np.array(self._loop_edges, dtype=np.int64),
            robust=robust,
            robust_parameter=parameter,
            max_iterations=self.config.max_iterations,
            generation=self._generation,
        )

    def optimize(self) -> Correction:
        """Optimize a snapshot now, in this thread; the graph is unchanged until :meth:`apply`."""
        return optimize_snapshot(self.snapshot())

    def apply(self, correction: Correction) -> None:
        """Take an optimization's poses; later nodes move rigidly with the latest one.

        Call it in the thread that calls :meth:`add_node`, at the moment the engine moves its
        particles by ``correction.transform``: from then on the engine's poses are in the
        corrected frame. A correction from before another applied correction is refused.
        """
        if correction.generation != self._generation:
            raise ValueError("stale correction: another correction was applied since its snapshot")
        n = correction.poses.shape[0]
        if n > self.graph.n_nodes:
            raise ValueError("the correction has more nodes than the graph")
        poses = self.graph.poses()
        poses[n:] = compose(correction.transform, poses[n:])
        poses[:n] = correction.poses
        self.graph.set_poses(poses)
        if self._last_input_pose is not None:
            self._last_input_pose = compose(correction.transform, self._last_input_pose)
        if correction.loop_weights.size:
            self._corrected_odometer = self._odometer[n - 1]
        self._generation += 1

    # -- views -----------------------------------------------------------------------------------

    @property
    def matcher(self) -> CorrelativeMatcher:
        return self._closure_search.matcher

    @property
    def n_nodes(self) -> int:
        return self.graph.n_nodes

    @property
    def submaps(self) -> tuple[Submap, ...]:
        return tuple(self._submaps)

    @property
    def closures(self) -> tuple[Closure, ...]:
        """Accepted closures (in the graph), oldest first."""
        return tuple(self._closures)

    def poses(self) -> np.ndarray:
        """Current node poses (n, 3), a copy."""
        return self.graph.poses()

    def timestamps(self) -> np.ndarray:
        return np.array(self._timestamps)

    def loop_segments(self) -> np.ndarray:
        """``(anchor xy, node xy)`` (k, 2, 2) of each accepted closure at the current poses."""
        poses = self.graph.poses()
        pairs = np.array([(c.anchor, c.node) for c in self._closures], dtype=np.int64)
        return poses[pairs.reshape(-1, 2)][:, :, :2].reshape(-1, 2, 2)

    def memory_bytes(self) -> int:
        """Bytes held: graph, submaps, the growing submap's points, cached stacks, nodes."""
        total = self.graph.memory_bytes() + sum(s.memory_bytes() for s in self._submaps)
        total += self._builder.memory_bytes() if self._builder is not None else 0
        total += self._closure_search.memory_bytes()
        return int(total + 16 * len(self._timestamps) + 200 * len(self._closures))

    # -- checkpoints -----------------------------------------------------------------------------

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to resume, as plain numpy arrays (``np.savez``-ready).

        The precomputation-stack cache is not saved (it is rebuilt on demand); the config is
        stored as its JSON text under ``"config_json"``.
        """
        edge_from, edge_to, measurements, information, robust = self.graph.edges()
        state: dict[str, np.ndarray] = {
            "version": np.array(_STATE_VERSION),
            "config_json": np.array(self.config.model_dump_json()),
            "poses": self.graph.poses(),
            "edge_from": edge_from,
            "edge_to": edge_to,
            "edge_measurements": measurements,
            "edge_information": information,
            "edge_robust": robust,
            "timestamps": np.array(self._timestamps, dtype=np.float64),
            "odometer": np.array(self._odometer, dtype=np.float64),
            "last_input_pose": (
                np.full(3, np.nan) if self._last_input_pose is None else self._last_input_pose
            ),
            "scalars": np.array(
                [self._corrected_odometer, self._closures_in_snapshot, self._generation],
                dtype=np.float64,
            ),
            "loop_edges": np.array(self._loop_edges, dtype=np.int64),
        }
        state.update(closures_state("closure", self._closures))
        state.update(closures_state("pending", self._pending))
        for k, submap in enumerate(self._submaps):
            state.update(submap_state(f"submap{k}", submap))
        state["n_submaps"] = np.array(len(self._submaps))
        state.update(builder_state("builder", self._builder))
        return state

    @classmethod
    def from_state_dict(
        cls, state: dict[str, np.ndarray], config: LoopClosureConfig | None = None
    ) -> LoopCloser:
        """Rebuild a loop closer from :meth:`state_dict` (``config`` overrides the saved one)."""
        if int(state["version"]) != _STATE_VERSION:
            raise ValueError(f"unsupported loop-closure state version {int(state['version'])}")
        if config is None:
            config = LoopClosureConfig.model_validate_json(str(state["config_json"]))
        closer = cls(config)
        for pose in state["poses"]:
            closer.graph.add_node(pose)
        edges = zip(
            state["edge_from"],
            state["edge_to"],
            state["edge_measurements"],
            state["edge_information"],
            state["edge_robust"],
            strict=True,
        )
        for i, j, z, info, robust in edges:
            closer.graph.add_edge(int(i), int(j), z, info, robust=bool(robust))
        closer._timestamps = [float(t) for t in state["timestamps"]]
        closer._odometer = [float(d) for d in state["odometer"]]
        last = np.asarray(state["last_input_pose"], dtype=np.float64)
        closer._last_input_pose = None if np.isnan(last).any() else last.copy()
        corrected, in_snapshot, generation = state["scalars"]
        closer._corrected_odometer = float(corrected)
        closer._closures_in_snapshot = int(in_snapshot)
        closer._generation = int(generation)
        closer._loop_edges = [int(e) for e in state["loop_edges"]]
        closer._closures = closures_from_state("closure", state)
        closer._pending = closures_from_state("pending", state)
        closer._submaps = [
            submap_from_state(f"submap{k}", state) for k in range(int(state["n_submaps"]))
        ]
        closer._builder = builder_from_state("builder", state, config.resolution)
        return closer

    # -- closure search --------------------------------------------------------------------------

    def _odometry_information(self, increment: np.ndarray, given: np.ndarray | None) -> np.ndarray:
        if given is None:
            return odometry_information(increment, self.config)
        given = np.asarray(given, dtype=np.float64)
        if given.shape != (3, 3) or not np.all(np.isfinite(given)):
            raise ValueError("odometry_information must be a finite 3x3 matrix")
        return given

    def _search(self, node: int, points: np.ndarray) -> SearchReport:
        """Match the node's scan against old submaps near it; add the closures that verify."""
        poses = self.graph.poses()
        travel = self._odometer[node] - self._corrected_odometer
        report, closures = self._closure_search.search(
            node, points, poses, self._odometer, travel, self._submaps
        )
        for closure in closures:
            self._verify_pairwise(closure, poses, report)
        return report

    def _verify_pairwise(self, closure: Closure, poses: np.ndarray, report: SearchReport) -> None:
        """Accept ``closure`` if pairwise confirmation is off or another closure agrees."""
        config = self.config
        if not config.pairwise_confirmation:
            self._accept(closure)
            report.accepted.append(closure.submap)
            return
        recent = [
            c
            for c in self._closures + self._pending
            if closure.node - c.node <= config.pairwise_window
        ]
        agreeing = [c for c in recent if self._agree(c, closure, poses)]
        self._pending = [
            c
            for c in self._pending
            if closure.node - c.node <= config.pairwise_window and c not in agreeing
        ]
        if not agreeing:
            self._pending.append(closure)
            report.pending.append(closure.submap)
            return
        for other in agreeing:
            if other not in self._closures:
                self._accept(other)
        self._accept(closure)
        report.accepted.append(closure.submap)

    def _agree(self, first: Closure, second: Closure, poses: np.ndarray) -> bool:
        odometer = self._odometer
        travel = abs(odometer[second.node] - odometer[first.node])
        travel += abs(odometer[second.anchor] - odometer[first.anchor])
        covariance = drift_covariance(
            travel, self.config.drift_per_metre, self.config.heading_drift_per_metre
        )
        error = pairwise_loop_error(first, second, poses)
        # Along a closure's weak axis (a corridor) the two need not agree.
        heading = float(first.measurement[2])
        error = without_axis(error, first.weak_axis, -heading)
        turn = float(between(poses[first.anchor], poses[second.anchor])[2])
        error = without_axis(error, second.weak_axis, turn - heading)
        return mahalanobis2(error, covariance) <= self.config.gate_chi2

    def _accept(self, closure: Closure) -> None:
        edge = self.graph.add_edge(
            closure.anchor, closure.node, closure.measurement, closure.information, robust=True
        )
        self._closures.append(closure)
        self._loop_edges.append(edge)
