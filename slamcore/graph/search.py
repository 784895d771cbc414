"""Closure search for one node: candidate submaps, branch-and-bound matches, single checks.

:class:`ClosureSearch` reads the graph's poses and the finished submaps and changes nothing:
it returns the closures that passed every check of a single match (score, border, ambiguity,
inliers, see-through, Mahalanobis gate; :mod:`slamcore.graph.verification`). The loop closer
then applies the pairwise check and adds the survivors to the graph.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from slamcore.geometry import between, transform_points, wrap_angles
from slamcore.graph.config import LoopClosureConfig
from slamcore.graph.correlative import CorrelativeMatcher, MatchResult
from slamcore.graph.submap import Submap
from slamcore.graph.verification import Closure, drift_covariance, mahalanobis2, without_axis

__all__ = ["ClosureSearch", "SearchReport", "matcher_from_config"]


@dataclass(slots=True)
class SearchReport:
    """What the closure search did for one node: candidates tried and why each was rejected.

    ``radius`` and ``window`` (m) are the candidate radius and the linear search half-width
    used; ``candidates``, ``accepted`` and ``pending`` hold submap indices; ``rejected`` maps a
    submap index to the first check it failed (``"overlap"``, ``"score"``, ``"border"``,
    ``"ambiguous"``, ``"inliers"``, ``"see-through"``, ``"gate"``); ``elapsed_s`` is the
    matching time of the verified matches.
    """

    node: int
    radius: float = 0.0
    window: float = 0.0
    candidates: list[int] = field(default_factory=list)
    accepted: list[int] = field(default_factory=list)
    pending: list[int] = field(default_factory=list)
    rejected: dict[int, str] = field(default_factory=dict)
    elapsed_s: float = 0.0


def matcher_from_config(config: LoopClosureConfig) -> CorrelativeMatcher:
    """The branch-and-bound matcher with the config's settings."""
    return CorrelativeMatcher(
        linear_window=config.linear_window,
        angular_window=config.angular_window,
        levels=config.levels,
        likelihood_sigma=config.likelihood_sigma,
        min_score=config.min_score,
        exclusion=config.ambiguity_exclusion,
        point_sigma=config.point_sigma,
        independent_points=config.independent_points,
        min_overlap=config.min_overlap,
    )


def edge_information(match_information: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Match information (anchor-frame x, y, theta) in the edge error's coordinates.

    The edge error's translation is in the node's frame, ``e_t = R^T dt`` with ``R`` the
    match pose's rotation, so ``Omega_e = B^T Omega B`` with ``B = diag(R, 1)``.
    """
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    information = rotation.T @ match_information @ rotation
    return 0.5 * (information + information.T)


class ClosureSearch:
    """Finds verified single closures of a node against old submaps.

    Parameters
    ----------
    config : the loop-closure settings.
    matcher : the scan-to-submap matcher.
    """

    def __init__(self, config: LoopClosureConfig, matcher: CorrelativeMatcher) -> None:
        self.config = config
        self.matcher = matcher
        self._stacks: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()

    def search(
        self,
        node: int,
        points: np.ndarray,
        poses: np.ndarray,
        odometer: list[float],
        travel: float,
        submaps: list[Submap],
    ) -> tuple[SearchReport, list[Closure]]:
        """Match ``points`` (m, 2, base frame) of ``node`` against old submaps near it.

        ``poses`` (n, 3) are the graph's node poses, ``odometer`` the travel (m) from the first
        node to each node, ``travel`` (m) the travel since the last applied correction, which
        sets the drift covariance, the candidate radius and the search windows.
        """
        config = self.config
        report = SearchReport(node=node)
        covariance = drift_covariance(
            travel, config.drift_per_metre, config.heading_drift_per_metre
        )
        sigma_xy = float(np.sqrt(covariance[0, 0]))
        sigma_theta = float(np.sqrt(covariance[2, 2]))
        report.radius = min(
            config.search_radius + config.gate_sigmas * sigma_xy, config.max_search_radius
        )
        report.window = float(
            np.clip(config.gate_sigmas * sigma_xy, config.linear_window, config.max_linear_window)
        )
        angular = float(
            np.clip(
                config.gate_sigmas * sigma_theta, config.min_angular_window, config.angular_window
            )
        )
        report.candidates = self._candidates(node, poses, odometer, submaps, report.radius)
        closures = []
        for index in report.candidates:
            submap = submaps[index]
            initial = between(poses[submap.anchor_node], poses[node])
            # Where the scan, placed at its estimate, hardly overlaps the submap, a search would
            # slide it into the submap (along a corridor) rather than compare the two.
            overlap = self._initial_overlap(submap, points, initial, sigma_xy)
            if overlap < config.min_initial_overlap:
                report.rejected[index] = "overlap"
                continue
            match = self.matcher.match(
                submap,
                points,
                initial,
                stack=self.stack(submap),
                linear_window=report.window,
                angular_window=angular,
            )
            reason = self._reject_reason(match)
            weak_axis = None
            if reason == "ambiguous":
                weak_axis = self._weak_axis(match)
                reason = "ambiguous" if weak_axis is None else self._reject_reason(match, True)
            gate = 0.0
            if reason is None:
                correction = between(initial, match.pose)
                correction = without_axis(correction, weak_axis, -float(initial[2]))
                gate = mahalanobis2(correction, covariance)
                reason = "gate" if gate > config.gate_chi2 else None
            if reason is not None:
                report.rejected[index] = reason
                continue
            information = match.information
            if weak_axis is not None:
                information = _without_axis_information(information, weak_axis)
            closures.append(
                Closure(
                    anchor=submap.anchor_node,
                    node=node,
                    submap=index,
                    measurement=match.pose,
                    information=edge_information(information, match.pose),
                    score=match.score,
                    ambiguity=match.ambiguity,
                    mahalanobis2=gate,
                    weak_axis=weak_axis,
                )
            )
            report.elapsed_s += match.elapsed_s
        return report, closures

    def stack(self, submap: Submap) -> tuple[np.ndarray, np.ndarray]:
        """The submap's precomputation stacks, from a small LRU cache."""
        stack = self._stacks.get(submap.index)
        if stack is None:
            stack = submap.precomputation_stack(self.config.likelihood_sigma, self.config.levels)
            if self.config.stack_cache_size > 0:
                self._stacks[submap.index] = stack
                while len(self._stacks) > self.config.stack_cache_size:
                    self._stacks.popitem(last=False)
        else:
            self._stacks.move_to_end(submap.index)
        return stack

    def memory_bytes(self) -> int:
        """Bytes of the cached precomputation stacks."""
        return int(sum(a.nbytes + b.nbytes for a, b in self._stacks.values()))

    def _candidates(
        self,
        node: int,
        poses: np.ndarray,
        odometer: list[float],
        submaps: list[Submap],
        radius: float,
    ) -> list[int]:
        """Finished submaps old enough and within ``radius`` of the node, nearest first."""
        config = self.config
        found: list[tuple[float, int]] = []
        for submap in submaps:
            last = int(submap.node_ids[-1])
            if node - last < config.min_node_gap:
                continue
            if odometer[node] - odometer[last] < config.min_travel_gap:
                continue
            centre = transform_points(poses[submap.anchor_node], submap.centre[None, :])[0]
            distance = float(np.hypot(*(centre - poses[node, :2])))
            if distance <= radius:
                found.append((distance, submap.index))
        return [index for _, index in sorted(found)[: config.max_candidates]]

    def _weak_axis(self, match: MatchResult) -> np.ndarray | None:
        """The unit vector (anchor frame) from the best to the second peak, when that peak is
        the scan slid without turning along the direction that the match's information says
        is unconstrained (a corridor); None otherwise (an alias) or when switched off."""
        config = self.config
        second = match.second_pose
        if not config.weak_axis_closures or second is None:
            return None
        turn = abs(float(wrap_angles(np.array([second[2] - match.pose[2]]))[0]))
        shift = second[:2] - match.pose[:2]
        length = float(np.hypot(*shift))
        if turn > config.weak_axis_max_turn or length == 0.0:
            return None
        axis = shift / length
        values, vectors = np.linalg.eigh(match.information[:2, :2])
        weakest = vectors[:, 0]
        degenerate = values[0] <= config.weak_axis_max_ratio * max(values[1], 1e-12)
        if not degenerate or abs(float(axis @ weakest)) < np.cos(config.weak_axis_max_angle):
            return None
        return axis

    def _initial_overlap(
        self, submap: Submap, points: np.ndarray, initial: np.ndarray, tolerance: float
    ) -> float:
        """Best overlap of the scan with the submap at its estimate shifted by up to the drift.

        Nine placements: the estimate and eight shifts of ``tolerance`` (m) in x and y.
        """
        shifts = tolerance * np.array([-1.0, 0.0, 1.0])
        return max(
            self.matcher.overlap(submap, points, initial + np.array([dx, dy, 0.0]))
            for dx in shifts
            for dy in shifts
        )

    def _reject_reason(self, match: MatchResult | None, weak_axis: bool = False) -> str | None:
        """The first single-match check that ``match`` fails, or None (``weak_axis``: the
        ambiguity is along a corridor, and the inlier share must then be higher)."""
        config = self.config
        if match is None:
            return "score"
        if match.at_border:
            return "border"
        if match.ambiguity > config.max_ambiguity and not weak_axis:
            return "ambiguous"
        inliers = config.weak_axis_min_inliers if weak_axis else config.min_inlier_fraction
        if match.inlier_fraction < inliers:
            return "inliers"
        if match.see_through_fraction > config.max_see_through:
            return "see-through"
        return None


def _without_axis_information(information: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """``information`` (3, 3, x, y, theta) with nothing left along the unit vector ``axis``
    (2,) of the translation: ``P^T I P`` with ``P`` the projection onto the rest."""
    projection = np.eye(3)
    projection[:2, :2] -= np.outer(axis, axis)
    projected = projection.T @ information @ projection
    return 0.5 * (projected + projected.T)
