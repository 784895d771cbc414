"""The engine with loop closure on a pose graph: nodes, corrections, shared maps, checkpoints."""

from __future__ import annotations

import numpy as np
from engine_world import LASER, feed, stream

from slamcore.engine import EngineConfig, build_engine, load_engine
from slamcore.geometry import compose
from slamcore.graph import Correction

CONFIG = EngineConfig().with_overrides(
    {
        "filter": {"particles": 6, "linear_update": 0.3, "resample_threshold": 0.9},
        "loop_closure": {"enabled": True, "min_node_gap": 10, "min_travel_gap": 3.0},
    }
)


def _shift(engine, offset) -> Correction:
    """A correction that moves the whole graph by ``offset`` (3,): what an optimization gives."""
    closer = engine.loop_closing.closer
    snapshot = closer.snapshot()
    previous = snapshot.graph.poses()
    poses = compose(np.asarray(offset, dtype=np.float64), previous)
    return Correction(
        poses=poses,
        previous_poses=previous,
        transform=np.asarray(offset, dtype=np.float64),
        loop_segments=np.zeros((0, 2, 2)),
        loop_weights=np.zeros(0),
        result=None,
        generation=snapshot.generation,
    )


def test_every_filter_update_is_a_graph_node():
    engine = build_engine(CONFIG, laser=LASER, seed=1)
    estimates = feed(engine, list(stream(30, seed=2)))
    assert engine.loop_closing.closer.n_nodes == engine.step + 1
    assert estimates[-1].diagnostics["loop_closure"]["nodes"] == engine.step + 1
    nodes = engine.loop_closing.closer.poses()
    _, path = engine.particle_set.path(engine.particle_set.best())
    assert np.abs(nodes[:, :2] - path[:, :2]).max() < 0.5  # the graph follows the filter


def test_a_correction_moves_trajectory_particles_and_map_and_shares_one_map():
    engine = build_engine(CONFIG, laser=LASER, seed=1)
    events = list(stream(40, seed=2))
    feed(engine, events[:60])
    before_traj = engine.trajectory()
    before_particles = engine.particles()[0]
    grid = engine.occupancy_grid()
    rows, cols = np.nonzero(grid.probabilities() > 0.65)
    before_centroid = np.array([cols.mean(), rows.mean()]) * grid.resolution + grid.origin
    engine._apply_correction(_shift(engine, [0.5, -0.2, 0.0]))
    after_traj = engine.trajectory()
    np.testing.assert_allclose(after_traj[:, 1] - before_traj[:, 1], 0.5, atol=1e-6)
    np.testing.assert_allclose(after_traj[:, 2] - before_traj[:, 2], -0.2, atol=1e-6)
    np.testing.assert_allclose(engine.particles()[0][:, 0] - before_particles[:, 0], 0.5)
    assert engine.loop_closing.corrections == 1
    breakdown = engine.maps.memory_breakdown()
    assert breakdown["exclusive_tiles"] == 0 and breakdown["shared_tiles"] > 0
    grid = engine.occupancy_grid()
    rows, cols = np.nonzero(grid.probabilities() > 0.65)
    after_centroid = np.array([cols.mean(), rows.mean()]) * grid.resolution + grid.origin
    np.testing.assert_allclose(after_centroid - before_centroid, [0.5, -0.2], atol=0.1)
    version, tiles = engine.changed_tiles(0)
    assert tiles is None  # the stream sends the whole rebuilt map
    estimates = feed(engine, events[60:])  # the filter goes on from the corrected poses
    assert len(estimates) == 10 and all(np.isfinite([e.x, e.y]).all() for e in estimates)
    assert engine.loop_closing.closer.n_nodes == engine.step + 1


def test_a_tiny_correction_leaves_particles_and_maps_alone():
    engine = build_engine(CONFIG, laser=LASER, seed=1)
    feed(engine, list(stream(20, seed=2)))
    maps, corrections = engine.maps, engine.loop_closing.corrections
    engine._apply_correction(_shift(engine, [0.001, 0.0, 0.0]))
    assert engine.maps is maps and engine.loop_closing.corrections == corrections


def test_checkpoint_with_loop_closure_resumes_bitwise(tmp_path):
    events = list(stream(30, seed=4))
    straight = build_engine(CONFIG, laser=LASER, seed=9)
    feed(straight, events)
    first = build_engine(CONFIG, laser=LASER, seed=9)
    feed(first, events[:21])
    first.save_checkpoint(tmp_path / "state.npz")
    resumed = load_engine(tmp_path / "state.npz")
    assert resumed.loop_closing.closer.n_nodes == first.loop_closing.closer.n_nodes
    feed(resumed, events[21:])
    np.testing.assert_array_equal(resumed.trajectory(), straight.trajectory())
    np.testing.assert_array_equal(
        resumed.loop_closing.closer.poses(), straight.loop_closing.closer.poses()
    )


def test_loop_closure_off_has_no_graph():
    engine = build_engine(EngineConfig(), laser=LASER)
    assert engine.loop_closing is None


def test_loop_segments_are_empty_without_loop_closure_and_shaped_with_it():
    assert build_engine(EngineConfig(), laser=LASER).loop_segments().shape == (0, 2, 2)
    engine = build_engine(CONFIG, laser=LASER, seed=1)
    feed(engine, list(stream(30, seed=2)))
    segments = engine.loop_segments()
    assert segments.ndim == 3 and segments.shape[1:] == (2, 2)
    assert segments.shape[0] == len(engine.loop_closing.closer.closures)
