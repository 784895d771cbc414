"""MLP degradation detector on the particle cloud (adaptive compensation paper, section 4).

The input is the (x, y) of 30 particles, normalized, flattened to 60 values; fully connected
layers with ReLU narrow down to a softmax over 2 outputs (not degraded, degraded). The layer
sizes 60-20-14-4-2 give 1,584 parameters (the paper: 1,608). Inference is plain numpy: about
ten small matrix products, no deep-learning framework.

Normalization
-------------
- ``"faithful"``: z-score per cloud and per axis, as the paper describes ("subtracting the
  mean and dividing by the standard deviation for each feature"). Dividing each axis by its
  own spread removes the very thing that signals degradation (how far and how anisotropically
  the particles spread), so only the ordering and correlation of the coordinates remain.
- ``"corrected"``: centre the cloud, rotate it into its principal axes, sort particles along
  the major axis, and divide by a fixed length scale (``CLOUD_SCALE_M``), so that the spread
  and its anisotropy reach the network in metres, independent of heading and particle order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from slamcore.degradation import _kernels as kernels

__all__ = [
    "CLOUD_SIZE",
    "CLOUD_SCALE_M",
    "LAYER_SIZES",
    "DegradationMLP",
    "normalize_cloud",
    "subsample_cloud",
    "default_weights_path",
    "load_mlp",
]

CLOUD_SIZE = 30
CLOUD_SCALE_M = 0.05
CLOUD_CLIP = 50.0
LAYER_SIZES = (2 * CLOUD_SIZE, 20, 14, 4, 2)
Normalization = Literal["faithful", "corrected"]


def default_weights_path() -> Path:
    return Path(__file__).with_name("mlp_weights.npz")


def subsample_cloud(poses: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Pick ``CLOUD_SIZE`` particle positions (x, y): the heaviest, or repeat when fewer."""
    xy = np.asarray(poses, dtype=np.float64)[:, :2]
    if xy.shape[0] == CLOUD_SIZE:
        return xy
    if xy.shape[0] > CLOUD_SIZE:
        order = np.arange(xy.shape[0]) if weights is None else np.argsort(-np.asarray(weights))
        return xy[np.sort(order[:CLOUD_SIZE])]
    return xy[np.arange(CLOUD_SIZE) % xy.shape[0]]


def normalize_cloud(xy: np.ndarray, mode: Normalization = "corrected") -> np.ndarray:
    """Normalize a (30, 2) cloud to the network's 60 inputs (see module notes)."""
    xy = np.asarray(xy, dtype=np.float64)
    centred = xy - xy.mean(axis=0)
    if mode == "faithful":
        spread = centred.std(axis=0)
        spread[spread < 1e-12] = 1.0
        return (centred / spread).ravel()
    if mode != "corrected":
        raise ValueError(f"mode: must be 'faithful' or 'corrected' (got {mode!r})")
    covariance = centred.T @ centred / max(len(centred), 1)
    _, vectors = np.linalg.eigh(covariance)
    major = (
        vectors[:, 1]
        if vectors[0, 1] > 0 or (vectors[0, 1] == 0 and vectors[1, 1] > 0)
        else -vectors[:, 1]
    )
    # signs fixed (major axis points to +x, minor is it turned by +90 deg) so that a cloud has
    # one normalized form, the same as the numba kernel's
    rotated = centred @ np.column_stack((major, [-major[1], major[0]]))
    rotated = rotated[np.argsort(rotated[:, 0], kind="stable")]
    return np.clip(rotated / CLOUD_SCALE_M, -CLOUD_CLIP, CLOUD_CLIP).ravel()


@dataclass
class DegradationMLP:
    """Weights ``w[i]`` (in, out) and biases ``b[i]`` (out,) of each layer; ReLU between."""

    weights: list[np.ndarray]
    biases: list[np.ndarray]
    normalization: Normalization = "corrected"

    @classmethod
    def initialize(
        cls, rng: np.random.Generator, normalization: Normalization = "corrected"
    ) -> DegradationMLP:
        """He-initialized network with ``LAYER_SIZES``."""
        weights, biases = [], []
        for fan_in, fan_out in zip(LAYER_SIZES[:-1], LAYER_SIZES[1:], strict=True):
            weights.append(rng.normal(0.0, np.sqrt(2.0 / fan_in), size=(fan_in, fan_out)))
            biases.append(np.zeros(fan_out))
        return cls(weights, biases, normalization)

    @property
    def n_parameters(self) -> int:
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))

    def forward(self, inputs: np.ndarray) -> np.ndarray:
        """Softmax probabilities (batch, 2) for normalized inputs (batch, 60)."""
        activation = np.atleast_2d(np.asarray(inputs, dtype=np.float64))
        last = len(self.weights) - 1
        for index, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            activation = activation @ w + b
            if index < last:
                activation = np.maximum(activation, 0.0)
        activation = activation - activation.max(axis=1, keepdims=True)
        exp = np.exp(activation)
        return exp / exp.sum(axis=1, keepdims=True)

    def degree(self, poses: np.ndarray, weights: np.ndarray | None = None) -> float:
        """Degradation degree ``c`` in [0, 1] of a particle cloud (N, >=2).

        Numba kernels (:mod:`slamcore.degradation._kernels`) for the four-layer network; the
        numpy :func:`normalize_cloud` and :meth:`forward` are the reference.
        """
        xy = np.ascontiguousarray(subsample_cloud(poses, weights), dtype=np.float64)
        if len(self.weights) != 4:
            return float(self.forward(normalize_cloud(xy, self.normalization)[None, :])[0, 1])
        inputs = np.empty(2 * xy.shape[0])
        if self.normalization == "faithful":
            kernels.normalize_cloud_faithful(xy, inputs)
        else:
            kernels.normalize_cloud_corrected(xy, CLOUD_SCALE_M, CLOUD_CLIP, inputs)
        return float(kernels.mlp_forward(inputs, *self._contiguous())[1])

    def _contiguous(self) -> tuple[np.ndarray, ...]:
        cached = getattr(self, "_kernel_arrays", None)
        if cached is None:
            cached = tuple(
                np.ascontiguousarray(a, dtype=np.float64)
                for pair in zip(self.weights, self.biases, strict=True)
                for a in pair
            )
            self._kernel_arrays = cached
        return cached

    def save(self, path: str | Path) -> None:
        arrays = {f"w{i}": w for i, w in enumerate(self.weights)}
        arrays |= {f"b{i}": b for i, b in enumerate(self.biases)}
        np.savez(path, normalization=np.array(self.normalization), **arrays)

    @classmethod
    def load(cls, path: str | Path | None = None) -> DegradationMLP:
        """Load weights (default: the shipped ``mlp_weights.npz`` beside this module)."""
        with np.load(path or default_weights_path()) as data:
            count = len(LAYER_SIZES) - 1
            weights = [data[f"w{i}"] for i in range(count)]
            biases = [data[f"b{i}"] for i in range(count)]
            normalization = str(data["normalization"])
        return cls(weights, biases, normalization)  # type: ignore[arg-type]


def load_mlp(kind: str, path: str | Path | None = None) -> DegradationMLP:
    """The shipped (or given) MLP of ``kind`` ``"mlp"`` (corrected) or ``"mlp_faithful"``.

    The shipped file holds both networks (``corrected_w0``.., ``faithful_w0``..); a file with
    one plain network (:meth:`DegradationMLP.save`) is loaded as it is.
    """
    source = path or default_weights_path()
    with np.load(source) as data:
        prefix = "faithful_" if kind == "mlp_faithful" else "corrected_"
        if f"{prefix}w0" not in data:
            return DegradationMLP.load(source)
        count = sum(1 for key in data.files if key.startswith(prefix + "w"))
        weights = [data[f"{prefix}w{i}"] for i in range(count)]
        biases = [data[f"{prefix}b{i}"] for i in range(count)]
    normalization = "faithful" if kind == "mlp_faithful" else "corrected"
    return DegradationMLP(weights, biases, normalization)
