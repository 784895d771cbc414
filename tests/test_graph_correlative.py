"""Branch-and-bound scan-to-submap matching on simulated rooms and corridors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from graph_sim import door_corridor, drive

from slamcore.geometry import between
from slamcore.graph.correlative import CorrelativeMatcher, angular_step
from slamcore.graph.submap import SubmapBuilder, voxel_filter
from slamcore.sim import make_world


def _submap_and_scans(world, first: int, last: int, max_range: float, duration_s: float = 40.0):
    run = drive(world, duration_s, spacing_m=0.3, scale_error=0.0, heading_bias_per_m=0.0)
    poses = run.true_poses
    builder = SubmapBuilder(0, first, poses[first], 0.05)

    def near(points):
        return points[np.hypot(points[:, 0], points[:, 1]) < max_range]

    for k in range(first, last):
        builder.insert(k, poses[k], near(run.points[k]))
    return builder.finish(), poses, [voxel_filter(near(p), 0.1) for p in run.points]


@pytest.fixture(scope="module")
def office():
    return _submap_and_scans(make_world("office", seed=0), 5, 15, max_range=12.0)


def test_matcher_recovers_a_known_offset_in_a_room(office):
    submap, poses, scans = office
    matcher = CorrelativeMatcher(linear_window=3.0, angular_window=math.radians(20.0))
    for k in (10, 18):
        truth = between(poses[5], poses[k])
        initial = truth + np.array([1.2, -0.8, 0.2])
        match = matcher.match(submap, scans[k], initial)
        assert match is not None
        assert np.hypot(*(match.pose[:2] - truth[:2])) < 0.05
        assert abs(match.pose[2] - truth[2]) < 0.01
        assert match.score > 0.8
        assert match.ambiguity < 0.85
        assert not match.at_border
        assert match.see_through_fraction < 0.05
        eigen = np.linalg.eigvalsh(match.information[:2, :2])
        assert eigen.min() > 0.2 * eigen.max()  # a room constrains both axes


def test_matcher_rejects_empty_scans_and_scans_off_the_submap(office):
    submap, poses, _ = office
    matcher = CorrelativeMatcher()
    assert matcher.match(submap, np.zeros((0, 2)), np.zeros(3)) is None
    assert matcher.match(submap, np.full((5, 2), np.nan), np.zeros(3)) is None
    far = np.array([200.0, 200.0, 0.0])
    assert matcher.match(submap, np.array([[1.0, 0.0], [0.0, 1.0]]), far) is None


def test_corridor_match_is_ambiguous_and_weak_along_the_corridor_axis():
    # the middle of the corridor world's 45 m east leg: both ends are out of the 8 m range
    submap, poses, scans = _submap_and_scans(
        make_world("corridor", seed=0), 50, 60, max_range=8.0, duration_s=45.0
    )
    assert np.all((poses[50:70, 0] > 12.0) & (poses[50:70, 0] < 32.0))
    k = 66
    truth = between(poses[50], poses[k])
    matcher = CorrelativeMatcher(linear_window=2.0, angular_window=math.radians(10.0))
    match = matcher.match(submap, scans[k], truth + np.array([0.3, 0.2, 0.05]))
    assert match is not None
    assert abs(match.pose[1] - truth[1]) < 0.05  # across the corridor it is sharp
    assert match.ambiguity > 0.9  # along it, a distinct pose fits as well
    # the robot heads east (theta ~ 0): x of the submap frame is the corridor axis
    assert abs(truth[2]) < 0.1
    information = match.information
    assert information[0, 0] < 0.05 * information[1, 1]
    covariance = np.linalg.inv(information)
    assert np.sqrt(covariance[0, 0]) > 3.0 * np.sqrt(covariance[1, 1])


def test_doors_every_seven_metres_make_a_one_period_search_ambiguous():
    submap, poses, scans = _submap_and_scans(door_corridor(), 40, 50, max_range=12.0)
    k = 45
    truth = between(poses[40], poses[k])
    matcher = CorrelativeMatcher(linear_window=8.0, angular_window=math.radians(5.0))
    # a guess one door period off: the window holds the right pose and the aliased one
    match = matcher.match(submap, scans[k], truth + np.array([7.0, 0.0, 0.0]))
    assert match is not None
    assert match.ambiguity > 0.85


def test_angular_step_moves_the_farthest_point_by_one_cell():
    step = angular_step(0.05, 10.0)
    assert 2.0 * 10.0 * math.sin(step / 2.0) == pytest.approx(0.05, rel=1e-6)
