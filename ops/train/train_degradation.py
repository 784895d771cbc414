"""Train the degradation MLPs and compare them with the Hessian detector (issue 5).

Reproducible end to end: simulate labelled particle clouds (ops/train/dataset.py),
train the 60-20-14-4-2 MLP with both normalizations (numpy Adam, seeded), pick the Hessian
detector's threshold on the training split, and report precision / recall / F1 on the
held-out split (held-out = different simulator seeds, i.e. other runs and other noise) and
the inference latency of each detector.

Run:
  NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python -m ops.train.train_degradation \
      --train-seeds 0 --test-seeds 1 --duration 120 --out slamcore/degradation/mlp_weights.npz
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ops.train.dataset import CloudSet, build_dataset
from ops.train.training import classification_scores, train_mlp
from slamcore.degradation import hessian_degrees
from slamcore.degradation.mlp import CLOUD_SIZE, DegradationMLP, normalize_cloud


def _cached(path: Path, seeds: tuple[int, ...], duration: float) -> CloudSet:
    if path.exists():
        return CloudSet.load(path)
    started = time.perf_counter()
    data = build_dataset(seeds=seeds, duration_s=duration)
    print(
        f"simulated {len(data)} clouds from seeds {seeds} in {time.perf_counter() - started:.0f} s"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    data.save(path)
    return data


def _augment(clouds: np.ndarray, labels: np.ndarray, copies: int, rng) -> tuple:
    """Random rotations of each cloud about its mean (the detector must not depend on heading)."""
    xy = [clouds[:, :CLOUD_SIZE, :2]]
    out_labels = [labels]
    for _ in range(copies):
        angle = rng.uniform(-np.pi, np.pi, size=len(clouds))
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        centred = clouds[:, :CLOUD_SIZE, :2] - clouds[:, :CLOUD_SIZE, :2].mean(
            axis=1, keepdims=True
        )
        xy.append(np.einsum("mij,mkj->mki", rotation, centred))
        out_labels.append(labels)
    return np.concatenate(xy), np.concatenate(out_labels)


def _inputs(xy: np.ndarray, mode: str) -> np.ndarray:
    return np.stack([normalize_cloud(cloud, mode) for cloud in xy])


def _latency_ms(function, argument, repeats: int = 2000) -> float:
    function(argument)
    started = time.perf_counter()
    for _ in range(repeats):
        function(argument)
    return (time.perf_counter() - started) / repeats * 1e3


def _best_threshold(degrees: np.ndarray, labels: np.ndarray) -> float:
    candidates = np.unique(np.round(degrees, 3))
    f1 = [classification_scores(degrees > t, labels.astype(bool))["f1"] for t in candidates]
    return float(candidates[int(np.argmax(f1))])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--test-seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--duration", type=float, default=120.0, help="sim seconds per run")
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--cache", type=Path, default=Path("artifacts/degradation"))
    parser.add_argument("--out", type=Path, default=None, help="write the weights here")
    args = parser.parse_args()
    tag = f"d{int(args.duration)}"
    train = _cached(
        args.cache / f"train_{'_'.join(map(str, args.train_seeds))}_{tag}.npz",
        tuple(args.train_seeds),
        args.duration,
    )
    test = _cached(
        args.cache / f"test_{'_'.join(map(str, args.test_seeds))}_{tag}.npz",
        tuple(args.test_seeds),
        args.duration,
    )
    print(f"train: {len(train)} clouds ({train.labels.mean():.2f} degraded), runs {train.names}")
    print(f"test:  {len(test)} clouds ({test.labels.mean():.2f} degraded), runs {test.names}")
    rng = np.random.default_rng(0)
    train_xy, train_labels = _augment(train.clouds, train.labels, 3, rng)
    test_xy = test.clouds[:, :CLOUD_SIZE, :2]
    truth = test.labels.astype(bool)
    models: dict[str, DegradationMLP] = {}
    print("\n| detector | precision | recall | F1 | accuracy | latency [ms] |")
    print("| --- | --- | --- | --- | --- | --- |")
    for mode, name in (("faithful", "mlp_faithful"), ("corrected", "mlp")):
        result = train_mlp(_inputs(train_xy, mode), train_labels, mode, epochs=args.epochs, seed=0)
        model = result.model
        models[name] = model
        predicted = model.forward(_inputs(test_xy, mode))[:, 1] > 0.5
        scores = classification_scores(predicted, truth)
        latency = _latency_ms(model.degree, test.clouds[0])
        print(
            f"| MLP, {mode} normalization | {scores['precision']:.3f} | {scores['recall']:.3f} | "
            f"{scores['f1']:.3f} | {scores['accuracy']:.3f} | {latency:.4f} |"
        )
    train_degree, _ = hessian_degrees(train.hessians)
    threshold = _best_threshold(train_degree, train.labels)
    test_degree, _ = hessian_degrees(test.hessians)
    scores = classification_scores(test_degree > threshold, truth)
    latency = _latency_ms(hessian_degrees, test.hessians[:1])
    print(
        f"| Hessian (threshold {threshold:.3f} from train) | {scores['precision']:.3f} | "
        f"{scores['recall']:.3f} | {scores['f1']:.3f} | {scores['accuracy']:.3f} | "
        f"{latency:.4f} |"
    )
    print(f"\nparameters per MLP: {models['mlp'].n_parameters}")
    if args.out is not None:
        arrays: dict[str, np.ndarray] = {"normalization": np.array("corrected")}
        for name, prefix in (("mlp", "corrected_"), ("mlp_faithful", "faithful_")):
            for i, (w, b) in enumerate(zip(models[name].weights, models[name].biases, strict=True)):
                arrays[f"{prefix}w{i}"] = w
                arrays[f"{prefix}b{i}"] = b
        for i, (w, b) in enumerate(zip(models["mlp"].weights, models["mlp"].biases, strict=True)):
            arrays[f"w{i}"] = w
            arrays[f"b{i}"] = b
        arrays["hessian_threshold"] = np.array(threshold)
        np.savez(args.out, **arrays)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
