"""Degradation detection and compensation (adaptive compensation paper)."""

import numpy as np
import pytest

from ops.train.training import _gradients, classification_scores, train_mlp
from slamcore.degradation import (
    DegradationMLP,
    _kernels,
    corrected_scores,
    faithful_scores,
    hessian_degradation,
    normalize_cloud,
    phi,
)
from slamcore.degradation.mlp import CLOUD_CLIP, CLOUD_SCALE_M, LAYER_SIZES, default_weights_path


def test_phi_is_one_at_half_and_falls_as_degradation_rises():
    assert phi(0.5) == pytest.approx(1.0)
    values = phi(np.linspace(0.0, 1.0, 11))
    assert np.all(np.diff(values) < 0.0)
    assert phi(1.0) == pytest.approx(-np.exp(0.7) + np.exp(0.35) + 1.0)


def test_phi_on_every_candidate_keeps_the_arg_max_and_the_gain_shrink_only_narrows_margins():
    scores = np.array([0.50, 0.70, 0.65])  # index 0 is the odometry pose
    assert np.argmax(faithful_scores(scores, 0.95)) == np.argmax(scores)
    shrunk = corrected_scores(scores, scores[0], 0.95)
    assert shrunk[1] - shrunk[0] < scores[1] - scores[0]
    assert np.argmax(shrunk) == np.argmax(scores)  # affine: the winner never changes
    # Algorithm 2 as written leaves the initial score unscaled: then phi can flip the choice
    assert faithful_scores(scores[1:2], 0.95)[0] < scores[0]
    np.testing.assert_allclose(corrected_scores(scores, scores[0], 0.2), scores)


def _reference_forward(model: DegradationMLP, x: np.ndarray) -> np.ndarray:
    activation = list(x)
    for layer, (w, b) in enumerate(zip(model.weights, model.biases, strict=True)):
        out = []
        for j in range(w.shape[1]):
            total = b[j]
            for i in range(w.shape[0]):
                total += activation[i] * w[i, j]
            out.append(max(total, 0.0) if layer < len(model.weights) - 1 else total)
        activation = out
    peak = max(activation)
    exp = [np.exp(a - peak) for a in activation]
    return np.array([e / sum(exp) for e in exp])


def test_mlp_outputs_equal_a_loop_reference():
    rng = np.random.default_rng(0)
    model = DegradationMLP.initialize(rng)
    x = rng.normal(size=LAYER_SIZES[0])
    np.testing.assert_allclose(model.forward(x[None])[0], _reference_forward(model, x), atol=1e-12)
    assert 1500 <= model.n_parameters <= 1700


def test_backpropagation_matches_finite_differences():
    rng = np.random.default_rng(1)
    model = DegradationMLP.initialize(rng)
    x = rng.normal(size=(8, LAYER_SIZES[0]))
    y = rng.integers(0, 2, size=8)
    _, grad_w, _ = _gradients(model, x, y)
    eps = 1e-6
    for layer, (i, j) in [(0, (3, 5)), (2, (1, 2)), (3, (0, 1))]:
        original = model.weights[layer][i, j]
        model.weights[layer][i, j] = original + eps
        plus, _, _ = _gradients(model, x, y)
        model.weights[layer][i, j] = original - eps
        minus, _, _ = _gradients(model, x, y)
        model.weights[layer][i, j] = original
        assert grad_w[layer][i, j] == pytest.approx((plus - minus) / (2 * eps), rel=1e-4, abs=1e-8)


def _clouds(rng: np.random.Generator, count: int, elongated: bool) -> np.ndarray:
    clouds = []
    for _ in range(count):
        spread = np.array([0.30, 0.02]) if elongated else np.array([0.03, 0.03])
        angle = rng.uniform(-np.pi, np.pi)
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        points = rng.normal(size=(30, 2)) * spread @ rotation.T + rng.uniform(-20, 20, 2)
        clouds.append(normalize_cloud(points, "corrected"))
    return np.array(clouds)


def test_training_separates_elongated_from_compact_clouds():
    rng = np.random.default_rng(2)
    x = np.concatenate([_clouds(rng, 150, True), _clouds(rng, 150, False)])
    y = np.concatenate([np.ones(150, int), np.zeros(150, int)])
    result = train_mlp(x, y, epochs=60, seed=0)
    assert result.losses[-1] < result.losses[0]
    test_x = np.concatenate([_clouds(rng, 50, True), _clouds(rng, 50, False)])
    test_y = np.concatenate([np.ones(50, bool), np.zeros(50, bool)])
    predicted = result.model.forward(test_x)[:, 1] > 0.5
    assert classification_scores(predicted, test_y)["f1"] > 0.9


def test_faithful_normalization_removes_the_spread():
    rng = np.random.default_rng(3)
    points = rng.normal(size=(30, 2))
    wide = normalize_cloud(points * [5.0, 0.1], "faithful")
    narrow = normalize_cloud(points, "faithful")
    np.testing.assert_allclose(wide, narrow, atol=1e-9)
    assert not np.allclose(normalize_cloud(points * [5.0, 0.1]), normalize_cloud(points))


def test_hessian_degree_is_zero_for_isotropic_and_near_one_for_a_corridor():
    assert hessian_degradation(np.diag([100.0, 100.0, 10.0])) == pytest.approx(0.0)
    assert hessian_degradation(np.diag([100.0, 0.01, 10.0])) > 0.98
    assert hessian_degradation(np.full((3, 3), np.nan)) == 1.0


def test_hessian_detector_is_one_half_at_its_threshold_and_reads_the_calibrated_one(tmp_path):
    from slamcore.degradation import HessianDetector, hessian_confidence, hessian_degrees
    from slamcore.degradation.hessian import HESSIAN_THRESHOLD, calibrated_threshold

    assert HessianDetector().threshold == HESSIAN_THRESHOLD == 0.45
    hessians = np.stack([np.diag([100.0, 100.0, 1.0]), np.diag([100.0, 1e-3, 1.0])])
    confidence, axes = HessianDetector()(hessians)
    raw, raw_axes = hessian_degrees(hessians)
    np.testing.assert_array_equal(confidence, hessian_confidence(raw, 0.45))
    np.testing.assert_array_equal(axes, raw_axes)
    assert confidence[0] < 0.01 and confidence[1] > 0.99
    calibrated = tmp_path / "weights.npz"
    np.savez(calibrated, hessian_threshold=np.array(0.52))
    assert HessianDetector.calibrated(calibrated).threshold == 0.52
    np.savez(tmp_path / "plain.npz", w0=np.zeros(1))
    assert calibrated_threshold(tmp_path / "plain.npz") == HESSIAN_THRESHOLD
    assert calibrated_threshold(tmp_path / "missing.npz") == HESSIAN_THRESHOLD


def test_shipped_weights_load_when_present():
    path = default_weights_path()
    if not path.exists():
        pytest.skip("mlp_weights.npz has not been trained yet (ops/train/train_degradation.py)")
    model = DegradationMLP.load(path)
    assert 0.0 <= model.degree(np.zeros((30, 3))) <= 1.0


def test_hessian_kernel_equals_the_scalar_detector_and_finds_the_weak_axis():
    rng = np.random.default_rng(7)
    roots = rng.normal(size=(25, 3, 3))
    hessians = np.einsum("nij,nkj->nik", roots, roots)
    hessians[0] = np.diag([50.0, 1e-3, 1.0])  # corridor along y
    hessians[1] = np.diag([1e-3, 50.0, 1.0])  # corridor along x
    hessians[2] = np.nan
    hessians[3] = 0.0
    hessians[4] = np.diag([4.0, 4.0, 1.0])  # isotropic, b = 0
    degrees, axes = np.empty(25), np.empty((25, 2))
    _kernels.hessian_degrees(np.ascontiguousarray(hessians), degrees, axes)
    np.testing.assert_allclose(degrees, [hessian_degradation(h) for h in hessians], atol=1e-12)
    np.testing.assert_allclose(np.abs(axes[0]), [0.0, 1.0])
    np.testing.assert_allclose(np.abs(axes[1]), [1.0, 0.0])
    for h, axis in zip(hessians[5:], axes[5:], strict=True):  # axis = smallest eigenvector
        values, vectors = np.linalg.eigh(h[:2, :2])
        assert abs(vectors[:, 0] @ axis) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("mode", ["faithful", "corrected"])
def test_cloud_normalization_kernels_equal_the_numpy_reference(mode):
    rng = np.random.default_rng(8)
    for scale in ([0.5, 0.01], [0.02, 0.3], [1.0, 1.0], [3.0, 0.1]):
        angle = rng.uniform(-np.pi, np.pi)
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        xy = np.ascontiguousarray(rng.normal(size=(30, 2)) * scale @ rotation.T + [5.0, -2.0])
        out = np.empty(60)
        if mode == "faithful":
            _kernels.normalize_cloud_faithful(xy, out)
        else:
            _kernels.normalize_cloud_corrected(xy, CLOUD_SCALE_M, CLOUD_CLIP, out)
        np.testing.assert_allclose(out, normalize_cloud(xy, mode), atol=1e-9)


def test_corrected_normalization_is_the_same_for_a_rotated_or_shuffled_cloud():
    rng = np.random.default_rng(9)
    xy = rng.normal(size=(30, 2)) * [0.4, 0.02]
    angle = 1.1
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    moved = (xy @ rotation.T + [3.0, 4.0])[rng.permutation(30)]
    np.testing.assert_allclose(normalize_cloud(moved), normalize_cloud(xy), atol=1e-9)


def test_mlp_kernel_degree_equals_the_numpy_forward():
    rng = np.random.default_rng(10)
    for normalization in ("faithful", "corrected"):
        model = DegradationMLP.initialize(rng, normalization)
        for _ in range(5):
            poses = rng.normal(size=(30, 3)) * [0.3, 0.05, 0.01]
            reference = model.forward(normalize_cloud(poses[:, :2], normalization)[None])[0, 1]
            assert model.degree(poses) == pytest.approx(reference, abs=1e-12)


def test_cloud_major_axis_kernel_equals_the_principal_eigenvector():
    rng = np.random.default_rng(11)
    for scale in ([1.0, 0.1], [0.1, 1.0], [0.5, 0.4]):
        xy = np.ascontiguousarray(rng.normal(size=(30, 2)) * scale @ [[0.8, -0.6], [0.6, 0.8]])
        axis = np.empty(2)
        _kernels.cloud_major_axis(xy, axis)
        centred = xy - xy.mean(axis=0)
        reference = np.linalg.eigh(centred.T @ centred)[1][:, 1]
        assert abs(axis @ reference) == pytest.approx(1.0, abs=1e-9)
