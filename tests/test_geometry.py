"""SE(2) array helpers against the scalar Pose2D implementation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from slamcore.geometry import between, compose, interpolate, inverse, transform_points, wrap_angles
from slamcore.types import Pose2D


def _poses(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack((rng.normal(size=(n, 2)) * 5, rng.uniform(-math.pi, math.pi, n)))


def test_compose_matches_pose2d_for_many_poses():
    a, b = _poses(50, 1), _poses(50, 2)
    out = compose(a, b)
    for k in range(50):
        expected = Pose2D.from_array(a[k]).compose(Pose2D.from_array(b[k]))
        assert out[k] == pytest.approx(expected.as_array())


def test_inverse_and_between_undo_compose():
    a, b = _poses(30, 3), _poses(30, 4)
    assert compose(a, inverse(a)) == pytest.approx(np.zeros((30, 3)), abs=1e-12)
    assert compose(a, between(a, b)) == pytest.approx(b)


def test_compose_broadcasts_one_pose_over_many():
    a = np.array([1.0, 2.0, math.pi / 2])
    b = _poses(5)
    out = compose(a[None, :], b)
    assert out.shape == (5, 3)
    assert out[0] == pytest.approx(compose(a, b[0]))


def test_wrap_angles_range():
    angles = np.array([-10.0, -math.pi, 0.0, math.pi, 10.0])
    wrapped = wrap_angles(angles)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    assert np.cos(wrapped) == pytest.approx(np.cos(angles))


def test_interpolate_endpoints_and_shortest_arc():
    a = np.array([0.0, 0.0, math.pi - 0.1])
    b = np.array([2.0, 4.0, -math.pi + 0.1])
    assert interpolate(a, b, 0.0) == pytest.approx(a)
    end = interpolate(a, b, 1.0)
    assert end[:2] == pytest.approx(b[:2]) and math.cos(end[2] - b[2]) == pytest.approx(1.0)
    middle = interpolate(a, b, 0.5)
    assert middle[:2] == pytest.approx([1.0, 2.0])
    assert abs(abs(middle[2]) - math.pi) < 1e-9  # through +-pi, not through 0


def test_interpolate_with_an_array_of_fractions():
    a, b = np.zeros(3), np.array([1.0, 0.0, 1.0])
    out = interpolate(np.tile(a, (3, 1)), np.tile(b, (3, 1)), np.array([0.0, 0.5, 1.0]))
    assert out[:, 0] == pytest.approx([0.0, 0.5, 1.0]) and out[:, 2] == pytest.approx([0, 0.5, 1])


def test_transform_points_maps_laser_points_to_the_world():
    pose = np.array([1.0, 1.0, math.pi / 2])
    points = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert transform_points(pose, points) == pytest.approx(np.array([[1.0, 2.0], [-1.0, 1.0]]))
    assert transform_points(pose, np.zeros((0, 2))).shape == (0, 2)


_coordinate = st.floats(-50.0, 50.0, allow_nan=False)
_angle = st.floats(-10.0, 10.0, allow_nan=False)
_pose = st.tuples(_coordinate, _coordinate, _angle)


@settings(max_examples=60, deadline=None)
@given(_pose, _pose, _pose)
def test_compose_is_associative_and_between_inverts_it(a, b, c):
    a, b, c = (np.array(p) for p in (a, b, c))
    left = compose(compose(a, b), c)
    right = compose(a, compose(b, c))
    assert left[:2] == pytest.approx(right[:2], abs=1e-9)
    assert math.cos(left[2] - right[2]) == pytest.approx(1.0)
    recovered = between(a, compose(a, b))
    assert recovered[:2] == pytest.approx(b[:2], abs=1e-9)
    assert math.cos(recovered[2] - b[2]) == pytest.approx(1.0)
