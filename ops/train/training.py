"""Supervised training of :class:`DegradationMLP` in plain numpy (Adam, cross-entropy).

The paper trains with BCE loss and Adam (its Table 1); with a two-way softmax, cross-entropy
on the softmax is the same objective. Full-batch or mini-batch, seeded, deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slamcore.degradation.mlp import DegradationMLP, Normalization

__all__ = ["TrainingResult", "train_mlp", "classification_scores"]


@dataclass
class TrainingResult:
    model: DegradationMLP
    losses: list[float]


def _gradients(
    model: DegradationMLP, inputs: np.ndarray, labels: np.ndarray
) -> tuple[float, list[np.ndarray], list[np.ndarray]]:
    activations = [inputs]
    last = len(model.weights) - 1
    for index, (w, b) in enumerate(zip(model.weights, model.biases, strict=True)):
        z = activations[-1] @ w + b
        activations.append(np.maximum(z, 0.0) if index < last else z)
    logits = activations[-1] - activations[-1].max(axis=1, keepdims=True)
    probabilities = np.exp(logits)
    probabilities /= probabilities.sum(axis=1, keepdims=True)
    batch = inputs.shape[0]
    target = np.zeros_like(probabilities)
    target[np.arange(batch), labels] = 1.0
    loss = float(-np.mean(np.log(probabilities[np.arange(batch), labels] + 1e-12)))
    delta = (probabilities - target) / batch
    grad_w: list[np.ndarray] = [np.empty(0)] * len(model.weights)
    grad_b: list[np.ndarray] = [np.empty(0)] * len(model.weights)
    for index in range(last, -1, -1):
        grad_w[index] = activations[index].T @ delta
        grad_b[index] = delta.sum(axis=0)
        if index > 0:
            delta = (delta @ model.weights[index].T) * (activations[index] > 0.0)
    return loss, grad_w, grad_b


def train_mlp(
    inputs: np.ndarray,
    labels: np.ndarray,
    normalization: Normalization = "corrected",
    epochs: int = 400,
    batch_size: int = 64,
    learning_rate: float = 3e-3,
    seed: int = 0,
) -> TrainingResult:
    """Train on normalized inputs (n, 60) and integer labels (n,) in {0, 1}."""
    rng = np.random.default_rng(seed)
    model = DegradationMLP.initialize(rng, normalization)
    params = model.weights + model.biases
    first = [np.zeros_like(p) for p in params]
    second = [np.zeros_like(p) for p in params]
    beta1, beta2, step = 0.9, 0.999, 0
    losses = []
    inputs = np.asarray(inputs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.int64)
    for _ in range(epochs):
        order = rng.permutation(len(inputs))
        epoch_loss = 0.0
        for start in range(0, len(order), batch_size):
            batch = order[start : start + batch_size]
            loss, grad_w, grad_b = _gradients(model, inputs[batch], labels[batch])
            epoch_loss += loss * len(batch)
            step += 1
            for index, grad in enumerate(grad_w + grad_b):
                first[index] = beta1 * first[index] + (1 - beta1) * grad
                second[index] = beta2 * second[index] + (1 - beta2) * grad * grad
                corrected_first = first[index] / (1 - beta1**step)
                corrected_second = second[index] / (1 - beta2**step)
                params[index] -= (
                    learning_rate * corrected_first / (np.sqrt(corrected_second) + 1e-8)
                )
        losses.append(epoch_loss / len(inputs))
    return TrainingResult(model, losses)


def classification_scores(predicted: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """Precision, recall, F1 and accuracy for boolean predictions (positive = degraded)."""
    predicted = np.asarray(predicted, dtype=bool)
    labels = np.asarray(labels, dtype=bool)
    true_positive = float(np.sum(predicted & labels))
    precision = true_positive / max(float(predicted.sum()), 1.0)
    recall = true_positive / max(float(labels.sum()), 1.0)
    f1 = 2 * precision * recall / max(precision + recall, 1e-12)
    accuracy = float(np.mean(predicted == labels))
    return {"precision": precision, "recall": recall, "f1": f1, "accuracy": accuracy}
