"""The seed papers' variants as engine options: configuration, hooks, detectors, dataset."""

from __future__ import annotations

import numpy as np
import pydantic
import pytest

from slamcore.degradation import (
    DegradationMonitor,
    hessian_confidence,
    hessian_degradation,
    hessian_degrees,
    load_mlp,
    phi,
)
from slamcore.degradation.mlp import DegradationMLP, default_weights_path
from slamcore.engine import EngineConfig, build_engine, load_engine
from slamcore.engine.apso import ApsoRefiner
from slamcore.engine.build import make_resampler
from slamcore.engine.config import VariantsConfig
from slamcore.engine.protocol import feed
from slamcore.engine.truncated_resampling import TruncatedResampler
from slamcore.engine.variants import (
    DegradationPrior,
    OdometryAcceptance,
    OdometryPreference,
    PhiWeighting,
    VariantHooks,
    build_hooks,
)


def _config(particles: int, variants: dict, resampling: str = "systematic") -> EngineConfig:
    """A small engine config without tracking, with ``variants`` and ``filter.resampling``."""
    return EngineConfig.model_validate(
        {
            "filter": {"particles": particles, "resampling": resampling},
            "tracking": {"enabled": False},
            "variants": variants,
        }
    )


def test_default_variants_are_the_gmapping_baseline_with_no_hooks():
    variants = VariantsConfig()
    assert variants.is_baseline
    assert build_hooks(variants) == VariantHooks(None, None, None, None)


@pytest.mark.parametrize(
    ("name", "variant"), [("truncated", "corrected"), ("truncated_faithful", "faithful")]
)
def test_resampling_option_selects_the_truncated_variant(name, variant):
    resampler = make_resampler(EngineConfig(filter={"resampling": name}).filter.resampling)
    assert isinstance(resampler, TruncatedResampler)
    assert resampler.variant == variant
    # files written before filter.resampling was the one knob still load, and mean the same
    legacy = EngineConfig.model_validate({"variants": {"resampling": name}})
    assert legacy.filter.resampling == name and legacy.variants == VariantsConfig()


def test_unknown_options_are_rejected():
    with pytest.raises(pydantic.ValidationError):
        EngineConfig(filter={"resampling": "stratified"})
    with pytest.raises(pydantic.ValidationError):
        VariantsConfig(degradation="lidar_magic")
    with pytest.raises(pydantic.ValidationError):
        VariantsConfig(apso={"iterations": 0})


def test_degradation_needs_a_monitor_fed_by_the_matcher():
    with pytest.raises(ValueError, match="DegradationMonitor"):
        build_hooks(VariantsConfig(degradation="hessian"))


def test_compensation_option_picks_acceptance_tempering_or_odometry_preference():
    monitor = DegradationMonitor("hessian")
    faithful = build_hooks(VariantsConfig(degradation="hessian", compensation="faithful"), monitor)
    assert isinstance(faithful.refine, OdometryAcceptance)
    assert faithful.score_weighting is None
    tempered = build_hooks(VariantsConfig(degradation="hessian", compensation="tempered"), monitor)
    assert isinstance(tempered.score_weighting, PhiWeighting) and tempered.refine is None
    corrected = build_hooks(VariantsConfig(degradation="hessian"), monitor)
    assert isinstance(corrected.refine, OdometryPreference)
    assert corrected.score_weighting is None
    both = build_hooks(VariantsConfig(degradation="hessian", apso={"enabled": True}), monitor)
    assert [type(r) for r in both.refine.refiners] == [ApsoRefiner, OdometryPreference]


def test_prior_compensation_trusts_odometry_only_above_half_degradation():
    monitor = DegradationMonitor("hessian")
    hooks = build_hooks(VariantsConfig(degradation="hessian", compensation="prior"), monitor)
    hook = hooks.prior_scale
    assert isinstance(hook, DegradationPrior) and hooks.refine is None
    assert hook() == 0.0  # before any match: no degradation known
    scales = []
    for degree in (0.0, 0.3, 0.5, 0.6, 0.8, 1.0):
        monitor.history.append(degree)
        scales.append(hook())
    assert scales[:3] == [0.0, 0.0, 0.0]  # phi(c) >= 1: the scan keeps full authority
    assert 0.0 < scales[3] < scales[4] < scales[5]
    assert scales[5] == pytest.approx(VariantsConfig().prior_scale)
    assert build_hooks(VariantsConfig(), None).prior_scale is None


def test_apso_at_resampling_spreads_the_copies_of_a_parent_and_never_lowers_a_fitness():
    hooks = build_hooks(VariantsConfig(apso={"at_resampling": True, "iterations": 8}), None)
    assert hooks.refine is None and isinstance(hooks.resample_refine, ApsoRefiner)
    target = np.array([0.04, -0.03, 0.01])

    def fitness(poses):  # a smooth peak a few cm from the parents
        return -np.sum(((poses - target) / np.array([0.05, 0.05, 0.02])) ** 2, axis=1)

    resampled = np.repeat(np.array([[0.0, 0.0, 0.0], [0.1, 0.1, 0.0]]), 5, axis=0)
    moved = hooks.resample_refine(resampled, fitness, np.random.default_rng(0))
    assert len(np.unique(resampled, axis=0)) == 2
    assert len(np.unique(moved.round(9), axis=0)) > 2  # the copies went their own ways
    assert np.all(fitness(moved) >= fitness(resampled) - 1e-12)


def _monitor_with(degrees, axes, starts) -> DegradationMonitor:
    monitor = DegradationMonitor("hessian")
    monitor.degrees = np.asarray(degrees, dtype=np.float64)
    monitor.axes = np.asarray(axes, dtype=np.float64)
    monitor.starts = np.asarray(starts, dtype=np.float64)
    return monitor


def test_odometry_preference_shrinks_only_the_correction_along_the_weak_axis():
    starts = np.array([[1.0, 2.0, 0.1], [1.0, 2.0, 0.1], [0.0, 0.0, 3.1]])
    modes = starts + np.array([[0.2, 0.1, 0.05], [0.2, 0.1, 0.05], [0.1, 0.0, 0.1]])
    axes = [[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    refined = OdometryPreference(_monitor_with([1.0, 0.2, 1.0], axes, starts))(modes, None, None)
    np.testing.assert_allclose(refined[0, :2], [1.0 + 0.2 * phi(1.0), 2.1])  # along x shrunk
    np.testing.assert_allclose(refined[1], modes[1])  # c < 0.5: phi > 1 is clipped, no change
    np.testing.assert_allclose(refined[2, :2], modes[2, :2])  # correction is across the axis
    assert refined[2, 2] == pytest.approx(3.2 - 2 * np.pi)  # heading wrapped, kept from match


def test_odometry_preference_passes_modes_through_before_any_match():
    modes = np.zeros((4, 3))
    assert OdometryPreference(DegradationMonitor("hessian"))(modes, None, None) is modes


def test_faithful_acceptance_keeps_a_match_only_when_phi_times_its_score_beats_odometry():
    starts = np.zeros((3, 3))
    modes = np.array([[0.1, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.0, 0.0]])
    count = 10

    def fitness(poses):  # log-likelihood over 10 points: per-point score 0.5 at odometry,
        return np.where(poses[:, 0] > 0.05, np.log(0.6), np.log(0.5)) * count  # 0.6 matched

    monitor = _monitor_with([0.2, 0.5, 1.0], np.zeros((3, 2)), starts)
    monitor.n_score_points = count
    acceptance = OdometryAcceptance(monitor)
    chosen = acceptance(modes, fitness, None)
    # phi(0.2) > 1 and phi(0.5) = 1 keep the better match; phi(1) * 0.6 = 0.24 < 0.5 does not
    np.testing.assert_allclose(chosen, [modes[0], modes[1], starts[2]])
    assert acceptance.accepted == [pytest.approx(2 / 3)]


def test_tempered_phi_weighting_keeps_every_rows_best_candidate():
    rng = np.random.default_rng(0)
    log_likelihood = -rng.random((5, 27)) * 50.0
    weighting = PhiWeighting(_monitor_with([0.0, 0.3, 0.5, 0.8, 1.0], np.zeros((5, 2)), None))
    weighed = weighting(log_likelihood, None)
    np.testing.assert_array_equal(weighed.argmax(axis=1), log_likelihood.argmax(axis=1))
    np.testing.assert_allclose(weighed[2], log_likelihood[2])  # phi(0.5) = 1
    spread = np.ptp(weighed, axis=1) / np.ptp(log_likelihood, axis=1)
    assert spread[4] < 1.0 < spread[0]  # a temperature: flatter when degraded


def test_vectorized_hessian_degrees_equal_the_scalar_detector():
    rng = np.random.default_rng(1)
    roots = rng.normal(size=(20, 3, 3))
    hessians = np.einsum("nij,nkj->nik", roots, roots)
    hessians[3] = np.diag([100.0, 1e-4, 5.0])
    hessians[4] = np.nan
    hessians[5] = 0.0
    degrees, axes = hessian_degrees(hessians)
    np.testing.assert_allclose(degrees, [hessian_degradation(h) for h in hessians], atol=1e-12)
    np.testing.assert_allclose(np.abs(axes[3]), [0.0, 1.0], atol=1e-9)  # weak axis is y
    np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0)


def test_mlp_monitor_gives_one_degree_and_the_cloud_major_axis(tmp_path):
    model = DegradationMLP.initialize(np.random.default_rng(2))
    monitor = DegradationMonitor("mlp", model)
    rng = np.random.default_rng(3)
    modes = np.column_stack([rng.normal(0, 0.5, 30), rng.normal(0, 0.01, 30), np.zeros(30)])

    class Batch:  # the fields of a MatchBatch that the monitor reads
        poses = modes
        hessians = np.broadcast_to(np.eye(3), (30, 3, 3))

    monitor.observe(modes, Batch)
    assert np.all(monitor.degrees == monitor.degrees[0])
    assert monitor.degrees[0] == pytest.approx(model.degree(modes))
    np.testing.assert_allclose(np.abs(monitor.axes[0]), [1.0, 0.0], atol=0.01)
    assert len(monitor.latencies) == 1


def test_load_mlp_reads_the_faithful_and_corrected_networks(tmp_path):
    corrected = DegradationMLP.initialize(np.random.default_rng(4), "corrected")
    faithful = DegradationMLP.initialize(np.random.default_rng(5), "faithful")
    arrays = {}
    for prefix, model in (("corrected_", corrected), ("faithful_", faithful)):
        for i, (w, b) in enumerate(zip(model.weights, model.biases, strict=True)):
            arrays[f"{prefix}w{i}"], arrays[f"{prefix}b{i}"] = w, b
    path = tmp_path / "weights.npz"
    np.savez(path, **arrays)
    cloud = np.random.default_rng(6).normal(size=(30, 3))
    for kind, model in (("mlp", corrected), ("mlp_faithful", faithful)):
        loaded = load_mlp(kind, str(path))
        assert loaded.normalization == model.normalization
        assert loaded.degree(cloud) == pytest.approx(model.degree(cloud))


@pytest.fixture(scope="module")
def corridor_events():
    from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

    sim = Simulator(make_world("corridor", seed=0), lidar=LIDAR_PRESETS["sick_lms"], seed=0)
    return sim.laser_spec, list(sim.stream(duration_s=8.0))


def _run(engine, events) -> None:
    for event in events:
        feed(engine, event.message)


@pytest.mark.parametrize(
    ("resampling", "variants"),
    [
        ("systematic", {}),
        ("truncated_faithful", {"apso": {"enabled": True}}),
        ("truncated", {"degradation": "hessian", "apso": {"enabled": True}}),
        ("systematic", {"degradation": "hessian", "compensation": "faithful"}),
        ("systematic", {"degradation": "hessian", "compensation": "tempered"}),
        ("systematic", {"degradation": "hessian", "compensation": "prior"}),
        ("systematic", {"apso": {"at_resampling": True}}),
    ],
    ids=[
        "baseline", "truncated_faithful+apso", "all_corrected", "alg2", "tempered", "prior",
        "apso_resampling",
    ],
)  # fmt: skip
def test_build_engine_runs_each_variant_and_the_detector_sees_every_update(
    corridor_events, resampling, variants
):
    laser, events = corridor_events
    engine = build_engine(_config(8, variants, resampling), laser, seed=0, record_matches=True)
    assert engine.proposal.match_observers == (engine.degradation_monitor,)
    _run(engine, events)
    assert engine.step >= 3
    trajectory = engine.trajectory()
    assert np.all(np.isfinite(trajectory))
    monitor = engine.degradation_monitor
    if variants.get("degradation"):
        assert len(monitor.history) == engine.step
        assert 0.0 <= min(monitor.history) <= max(monitor.history) <= 1.0
    if variants.get("compensation") == "prior":  # one prior scale per filter update
        assert len(engine.proposal.prior_scale.scales) == engine.step
    if variants.get("apso", {}).get("at_resampling"):  # one swarm per resampling
        assert len(engine.resample_refine.gains) == engine.n_resamples > 0


def _along_track_drift(variants: dict, duration_s: float = 30.0) -> float:
    """Sum over the filter updates of the mean along-track move of the scan-match modes away
    from their odometry predictions, in the featureless first leg of the simulated corridor."""
    from slamcore.geometry import between
    from slamcore.sim import LIDAR_PRESETS, Simulator, make_world

    sim = Simulator(make_world("corridor", seed=0), lidar=LIDAR_PRESETS["tim781"], seed=0)
    engine = build_engine(_config(10, variants), sim.laser_spec, seed=0, record_matches=True)
    monitor, step, drift = engine.degradation_monitor, 0, 0.0
    for event in sim.stream(duration_s=duration_s):
        if event.kind == "odom":
            engine.add_odometry(event.message)
        elif event.kind == "scan":
            engine.add_scan(event.message)
            if engine.step > step >= 0 and monitor.batch is not None:
                moved = between(monitor.starts, np.asarray(monitor.batch.poses))
                drift += float(np.mean(moved[:, 0]))
            step = engine.step
    return drift


def test_prior_compensation_stops_the_match_sliding_back_along_a_corridor():
    # 30 s of driving east down the first leg (about 21 m): the odometry is within 0.5 %, so a
    # right matcher moves the particles by centimetres; the maximum-likelihood match slides
    # them back metres (docs/benchmarks.md, ops/experiments/match_drift.py)
    plain = _along_track_drift({})
    held = _along_track_drift({"degradation": "hessian", "compensation": "prior"})
    assert plain < -0.5
    assert abs(held) < 0.4 * abs(plain)  # measured: -4.1 m against -0.95 m


def test_same_seed_gives_the_same_trajectory_with_all_variants(corridor_events):
    laser, events = corridor_events
    config = _config(6, {"degradation": "hessian", "apso": {"enabled": True}}, "truncated")
    runs = []
    for _ in range(2):
        engine = build_engine(config, laser, seed=3)
        _run(engine, events)
        runs.append(engine.trajectory())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_simulated_clouds_have_one_cloud_and_hessian_per_filter_update():
    from ops.train.dataset import CloudSet, simulate_clouds

    corridor = simulate_clouds("corridor", seed=0, particles=6, duration_s=8.0, lidar="sick_lms")
    office = simulate_clouds("office", seed=0, particles=6, duration_s=8.0, lidar="sick_lms")
    assert len(corridor) >= 2 and len(office) >= 2
    assert corridor.clouds.shape[1:] == (6, 3) and corridor.hessians.shape[1:] == (3, 3)
    assert set(corridor.labels) == {1} and set(office.labels) == {0}
    both = CloudSet.concatenate([corridor, office])
    assert both.names == ["corridor:0", "office:0"]
    assert set(both.groups) == {0, 1}


def test_shipped_weights_hold_both_networks():
    if not default_weights_path().exists():
        pytest.skip("mlp_weights.npz has not been trained yet (ops/train/train_degradation.py)")
    assert load_mlp("mlp").normalization == "corrected"
    assert load_mlp("mlp_faithful").normalization == "faithful"


def test_hessian_confidence_is_one_half_at_the_threshold_and_rises_with_the_degree():
    raw = np.array([0.0, 0.3, 0.45, 0.6, 1.0])
    confidence = hessian_confidence(raw, threshold=0.45)
    assert confidence[2] == pytest.approx(0.5)
    assert np.all(np.diff(confidence) > 0.0)
    assert confidence[0] < 0.01 and confidence[-1] > 0.99
    reference = 1.0 / (1.0 + np.exp(-(raw - 0.45) / 0.05))  # the kernel against numpy
    np.testing.assert_allclose(confidence, reference, rtol=1e-12)


def test_variants_are_selectable_from_the_engine_config_and_survive_a_checkpoint(tmp_path):
    config = EngineConfig.model_validate(
        {
            "filter": {"particles": 4, "resampling": "truncated"},
            "variants": {"degradation": "hessian"},
        }
    )
    engine = build_engine(config, seed=0)
    assert isinstance(engine.resampler, TruncatedResampler)
    assert engine.proposal.match_observers == (engine.degradation_monitor,)
    assert isinstance(engine.proposal.refine, OdometryPreference)
    path = tmp_path / "variants.npz"
    engine.save_checkpoint(path)
    resumed = load_engine(path)
    assert resumed.config.variants == config.variants
    assert isinstance(resumed.resampler, TruncatedResampler)
    assert resumed.proposal.match_observers == (resumed.degradation_monitor,)
    assert build_engine(EngineConfig(), seed=0).degradation_monitor is None
