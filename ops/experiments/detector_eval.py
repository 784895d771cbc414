"""Evaluate the shipped degradation detectors on a held-out cloud set, overall and per run.

Run from the repository root (after ops/train/train_degradation.py has cached the held-out clouds):
  NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python -m ops.experiments.detector_eval \
      artifacts/degradation/test_1_d120.npz
"""

from __future__ import annotations

import sys
import time

import numpy as np

from ops.train.dataset import CloudSet
from ops.train.training import classification_scores
from slamcore.degradation import hessian_confidence, hessian_degrees, make_monitor
from slamcore.engine.config import VariantsConfig


def _latency_ms(function, repeats: int = 3000) -> float:
    function()
    best = float("inf")
    for _ in range(3):
        started = time.perf_counter()
        for _ in range(repeats):
            function()
        best = min(best, (time.perf_counter() - started) / repeats)
    return best * 1e3


def main() -> None:
    data = CloudSet.load(sys.argv[1])
    truth = data.labels.astype(bool)
    predictions = {}
    latencies = {}
    for kind in ("mlp_faithful", "mlp", "hessian"):
        variants = VariantsConfig(degradation=kind)
        monitor = make_monitor(variants.degradation, variants.mlp_weights)
        if kind == "hessian":
            degrees = np.array(
                [hessian_confidence(hessian_degrees(h[None])[0], monitor.hessian_threshold)[0]
                 for h in data.hessians]
            )  # fmt: skip
        else:
            degrees = np.array([monitor.mlp.degree(cloud) for cloud in data.clouds])
        predictions[kind] = degrees > 0.5

        class Batch:  # what the proposal hands its match observers once per update
            poses = data.clouds[0]
            hessians = np.repeat(data.hessians[:1], data.clouds.shape[1], axis=0)

        latencies[kind] = _latency_ms(lambda m=monitor: m.observe(Batch.poses, Batch, 90))
    print(f"{len(data)} clouds, runs {data.names}\n")
    print("| detector | precision | recall | F1 | accuracy | latency per update [ms] |")
    print("| --- | --- | --- | --- | --- | --- |")
    for kind, predicted in predictions.items():
        s = classification_scores(predicted, truth)
        print(
            f"| {kind} | {s['precision']:.3f} | {s['recall']:.3f} | {s['f1']:.3f} "
            f"| {s['accuracy']:.3f} | {latencies[kind]:.4f} |"
        )
    print(
        "\n| run | label | clouds | " + " | ".join(f"{k} says degraded" for k in predictions) + " |"
    )
    print("| --- | --- | --- |" + " --- |" * len(predictions))
    for group, name in enumerate(data.names):
        mask = data.groups == group
        shares = " | ".join(f"{np.mean(p[mask]) * 100:.0f} %" for p in predictions.values())
        print(f"| {name} | {int(data.labels[mask][0])} | {int(mask.sum())} | {shares} |")


if __name__ == "__main__":
    main()
