"""The loop closer on simulated drives: closing a loop, refusing aliased corridors, the API."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from graph_sim import door_corridor, drive, feed
from pydantic import ValidationError

from slamcore.geometry import between, wrap_angles
from slamcore.graph import LoopCloser, LoopClosureConfig, optimize_snapshot
from slamcore.sim import make_world

FAST = {"search_every": 2, "submap_nodes": 8}


def _closure_errors(closer: LoopCloser, true_poses: np.ndarray) -> np.ndarray:
    """Translation error (m) of each accepted closure's measurement against the truth, in the
    directions it constrains (a corridor closure says nothing along its weak axis)."""
    errors = []
    for closure in closer.closures:
        truth = between(true_poses[closure.anchor], true_poses[closure.node])
        error = closure.measurement[:2] - truth[:2]
        if closure.weak_axis is not None:
            error = error - closure.weak_axis * float(closure.weak_axis @ error)
        errors.append(np.hypot(*error))
    return np.array(errors)


@pytest.fixture(scope="module")
def loop_drive():
    # 1.7 laps of the 40 m ring: the second lap passes the corners of the first
    world = make_world("loop", seed=0)
    return drive(world, 330.0, spacing_m=0.8, heading_bias_per_m=0.0008, repeat=True, seed=0)


def test_loop_closer_closes_the_loop_and_pulls_poses_to_the_truth(loop_drive):
    run = loop_drive
    closer = LoopCloser(LoopClosureConfig(**FAST))
    feed(closer, run)
    correction = closer.optimize()
    closer.apply(correction)
    before = np.hypot(*(run.drifted_poses[:, :2] - run.true_poses[:, :2]).T)
    after = np.hypot(*(closer.poses()[:, :2] - run.true_poses[:, :2]).T)
    assert before.max() > 2.0
    assert len(closer.closures) >= 2
    assert np.all(_closure_errors(closer, run.true_poses) < 0.2)
    assert all(c.weak_axis is None for c in closer.closures)  # weak-axis closures are off
    assert np.all(correction.loop_weights > 0.5)  # right closures keep their weight
    assert after.max() < 0.5 * before.max()
    assert after.mean() < 0.7 * before.mean()
    heading_error = np.abs(wrap_angles(closer.poses()[:, 2] - run.true_poses[:, 2]))
    assert heading_error.max() < 0.05
    assert closer.memory_bytes() < 20_000_000


@pytest.mark.parametrize(
    "scale_error, heading_bias, seed", [(0.03, 0.0, 0), (-0.04, 0.0, 3), (-0.02, 0.0005, 4)]
)
def test_doors_every_seven_metres_produce_no_false_closure(scale_error, heading_bias, seed):
    run = drive(
        door_corridor(),
        400.0,
        scale_error=scale_error,
        heading_bias_per_m=heading_bias,
        seed=seed,
    )
    closer = LoopCloser(LoopClosureConfig(**FAST))
    feed(closer, run)
    # a false closure here would be off by a door period or by a slide along the corridor
    assert np.all(_closure_errors(closer, run.true_poses) < 0.5)


def test_snapshot_optimizes_in_a_thread_while_nodes_keep_coming(loop_drive):
    run = loop_drive
    closer = LoopCloser(LoopClosureConfig(**FAST, closures_per_optimization=1000))
    n_first = 215
    for k in range(n_first):
        closer.add_node(run.timestamps[k], run.drifted_poses[k], run.points[k])
    assert len(closer.closures) >= 1
    snapshot = closer.snapshot()
    results = []
    worker = threading.Thread(target=lambda: results.append(optimize_snapshot(snapshot)))
    worker.start()
    for k in range(n_first, n_first + 5):  # add_node does not wait for the optimization
        closer.add_node(run.timestamps[k], run.drifted_poses[k], run.points[k])
    worker.join()
    correction = results[0]
    assert correction.poses.shape == (n_first, 3)
    old_tail = closer.poses()[n_first:]
    closer.apply(correction)
    np.testing.assert_allclose(closer.poses()[:n_first], correction.poses)
    # nodes added meanwhile move rigidly with the latest snapshot node
    np.testing.assert_allclose(closer.poses()[n_first:], correction.correct(old_tail), atol=1e-9)
    np.testing.assert_allclose(
        between(closer.poses()[n_first - 1], closer.poses()[n_first]),
        between(run.drifted_poses[n_first - 1], run.drifted_poses[n_first]),
        atol=1e-9,
    )
    with pytest.raises(ValueError, match="stale"):
        closer.apply(correction)
    assert correction.loop_segments.shape == (len(snapshot.loop_edges), 2, 2)


def test_weak_axis_closures_along_the_ring_fix_only_the_cross_axis_and_heading(loop_drive):
    run = loop_drive
    closer = LoopCloser(LoopClosureConfig(**FAST, weak_axis_closures=True))
    feed(closer, run)
    correction = closer.optimize()
    closer.apply(correction)
    assert np.all(_closure_errors(closer, run.true_poses) < 0.2)  # in the constrained axes
    weak = [c for c in closer.closures if c.weak_axis is not None]
    assert 0 < len(weak) < len(closer.closures)
    for c in weak:
        assert np.isclose(np.linalg.norm(c.weak_axis), 1.0)
        cos, sin = np.cos(c.measurement[2]), np.sin(c.measurement[2])
        along = np.array([[cos, sin], [-sin, cos]]) @ c.weak_axis  # in the node's frame
        assert along @ c.information[:2, :2] @ along < 1e-6 * np.trace(c.information[:2, :2])
    # right closures keep their weight (DCS may halve a few whose heading is off by 1 degree)
    assert np.mean(correction.loop_weights > 0.5) >= 0.9
    before = np.hypot(*(run.drifted_poses[:, :2] - run.true_poses[:, :2]).T)
    after = np.hypot(*(closer.poses()[:, :2] - run.true_poses[:, :2]).T)
    assert after.mean() < 0.7 * before.mean()


def test_closures_with_weak_axes_survive_the_state_dict(loop_drive):
    run = loop_drive
    closer = LoopCloser(LoopClosureConfig(**FAST, weak_axis_closures=True))
    feed(closer, run)
    restored = LoopCloser.from_state_dict(closer.state_dict())
    assert len(restored.closures) == len(closer.closures) > 0
    for a, b in zip(restored.closures, closer.closures, strict=True):
        assert (a.weak_axis is None) == (b.weak_axis is None)
        if a.weak_axis is not None:
            np.testing.assert_array_equal(a.weak_axis, b.weak_axis)
        np.testing.assert_array_equal(a.information, b.information)


def test_state_dict_round_trip_resumes_identically(loop_drive):
    run = loop_drive
    closer = LoopCloser(LoopClosureConfig(**FAST))
    for k in range(60):
        closer.add_node(run.timestamps[k], run.drifted_poses[k], run.points[k])
    state = closer.state_dict()
    assert all(isinstance(v, np.ndarray) for v in state.values())
    restored = LoopCloser.from_state_dict(state)
    assert restored.config == closer.config
    for k in range(60, 70):
        for c in (closer, restored):
            c.add_node(run.timestamps[k], run.drifted_poses[k], run.points[k])
    np.testing.assert_array_equal(restored.poses(), closer.poses())
    assert len(restored.submaps) == len(closer.submaps)
    for a, b in zip(restored.submaps, closer.submaps, strict=True):
        np.testing.assert_array_equal(a.distance, b.distance)
        np.testing.assert_array_equal(a.observed_bits, b.observed_bits)
    np.testing.assert_array_equal(restored.graph.edges()[2], closer.graph.edges()[2])


def test_add_node_edge_cases():
    closer = LoopCloser(LoopClosureConfig(submap_nodes=2))
    wall = np.column_stack((np.full(50, 3.0), np.linspace(-2, 2, 50)))
    assert closer.add_node(0.0, np.zeros(3), wall) == 0
    # an empty scan and NaN points still add nodes
    assert closer.add_node(0.1, np.array([0.5, 0.0, 0.0]), np.zeros((0, 2))) == 1
    assert closer.add_node(0.2, np.array([1.0, 0.0, 0.0]), np.full((3, 2), np.nan)) == 2
    # zero motion
    assert closer.add_node(0.3, np.array([1.0, 0.0, 0.0]), wall) == 3
    assert closer.n_nodes == 4 and len(closer.submaps) == 2
    with pytest.raises(ValueError):
        closer.add_node(0.4, np.array([np.inf, 0.0, 0.0]), wall)
    with pytest.raises(ValueError):
        closer.add_node(0.4, np.zeros(3), wall, odometry_information=np.eye(2))
    assert not closer.optimization_due
    correction = closer.optimize()  # no closures: nothing moves
    np.testing.assert_allclose(correction.poses, closer.poses(), atol=1e-9)
    assert closer.loop_segments().shape == (0, 2, 2)


def test_config_has_limits_and_forbids_unknown_fields():
    with pytest.raises(ValidationError):
        LoopClosureConfig(resolution=0.0)
    with pytest.raises(ValidationError):
        LoopClosureConfig(submap_size=10)
    with pytest.raises(ValidationError):
        LoopClosureConfig(robust="cauchy")
    with pytest.raises(ValidationError):
        LoopClosureConfig(linear_window=5.0, max_linear_window=4.0)
    for name, field in LoopClosureConfig.model_fields.items():
        assert field.description, name
