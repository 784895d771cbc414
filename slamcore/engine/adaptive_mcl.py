"""The adaptive parts of Monte Carlo localization: KLD-sampling, augmented MCL, the score.

- :class:`KldSampler` resamples to as many particles as the belief's spread needs (Fox,
  "Adapting the sample size in particle filters through KLD-sampling", IJRR 2003, Table 1).
- :class:`LikelihoodAverages` keeps the short- and long-term averages of the measurement
  likelihood and says which fraction of a resampled set should be random poses (augmented MCL,
  Thrun, Burgard and Fox, *Probabilistic Robotics* 2005, section 8.3.5, Table 8.3).
- :func:`localization_score` is the VDA 5050 ``localizationScore`` in [0, 1].

Each part takes plain values, so a test builds one without a config; the localizer
(:mod:`slamcore.engine.localization`) orchestrates them.
"""

from __future__ import annotations

import math

import numpy as np

from slamcore.engine import _localization_kernels as kernels
from slamcore.grid import OccupancyGrid

__all__ = [
    "FreeSpace",
    "KldSampler",
    "LikelihoodAverages",
    "localization_score",
    "score_summary",
    "spread_xy",
]


class KldSampler:
    """Draw a new particle set, its size adapted between ``min_count`` and ``max_count``.

    Parameters
    ----------
    min_count, max_count : bounds of the set's size [min_particles, max_particles].
    kld_err, kld_z : Fox's epsilon and z_(1-delta) [kld_err, kld_z].
    bin_xy, bin_theta : histogram bin (m, rad).
    """

    def __init__(
        self,
        min_count: int,
        max_count: int,
        kld_err: float,
        kld_z: float,
        bin_xy: float,
        bin_theta: float,
    ) -> None:
        if not 1 <= min_count <= max_count:
            raise ValueError(f"need 1 <= min_count <= max_count, got {min_count}, {max_count}")
        self.min_count, self.max_count = int(min_count), int(max_count)
        self.kld_err, self.kld_z = float(kld_err), float(kld_z)
        self.bin_xy, self.bin_theta = float(bin_xy), float(bin_theta)

    def draw(self, poses: np.ndarray, weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Indices (n,) into ``poses`` (N, 3) drawn by ``weights`` (N,, normalized)."""
        cumulative = np.cumsum(weights)
        cumulative /= cumulative[-1]
        uniforms = rng.random(self.max_count)
        parents = np.empty(self.max_count, dtype=np.int64)
        count = kernels.kld_draw(
            cumulative,
            uniforms,
            np.ascontiguousarray(poses, dtype=np.float64),
            self.bin_xy,
            self.bin_theta,
            self.kld_err,
            self.kld_z,
            self.min_count,
            self.max_count,
            parents,
        )
        return parents[:count].copy()


class LikelihoodAverages:
    """Short- and long-term averages of the measurement likelihood (augmented MCL).

    Parameters
    ----------
    alpha_slow, alpha_fast : rates of the two exponential averages, ``0 <= alpha_slow <<
        alpha_fast`` [recovery_alpha_slow, recovery_alpha_fast]; both 0 turn recovery off.
    max_fraction : cap of the random fraction.
    max_ratio : inject only while ``w_fast / w_slow`` is below this (1 = always, as in the
        book); a ward full of unmapped beds lowers the likelihood gradually and a little, a
        kidnapping at once and a lot.
    """

    def __init__(
        self, alpha_slow: float, alpha_fast: float, max_fraction: float, max_ratio: float = 1.0
    ) -> None:
        self.alpha_slow, self.alpha_fast = float(alpha_slow), float(alpha_fast)
        self.max_fraction, self.max_ratio = float(max_fraction), float(max_ratio)
        self.w_slow = 0.0
        self.w_fast = 0.0

    @property
    def enabled(self) -> bool:
        return self.alpha_slow > 0.0 or self.alpha_fast > 0.0

    def reset(self) -> None:
        """Forget the averages (a new initial pose or a global start, as AMCL's ``pf_init``)."""
        self.w_slow = self.w_fast = 0.0

    def update(self, w_avg: float) -> float:
        """Take one step's average likelihood; returns the fraction of random particles.

        Notes
        -----
        Probabilistic Robotics, Table 8.3, lines 8-10 and 13: ``max(0, 1 - w_fast / w_slow)``.
        The averages start at the first value (AMCL starts them at 0, which injects nothing
        until they have grown).
        """
        if not self.enabled or not math.isfinite(w_avg):
            return 0.0
        if self.w_slow == 0.0:
            self.w_slow = self.w_fast = w_avg
        else:
            self.w_slow += self.alpha_slow * (w_avg - self.w_slow)
            self.w_fast += self.alpha_fast * (w_avg - self.w_fast)
        if self.w_slow <= 0.0:
            return 0.0
        ratio = self.w_fast / self.w_slow
        if ratio >= self.max_ratio:
            return 0.0
        return float(min(max(0.0, 1.0 - ratio), self.max_fraction))

    def state(self) -> list[float]:
        return [self.w_slow, self.w_fast]

    def load(self, state) -> None:
        self.w_slow, self.w_fast = (float(v) for v in state)


class FreeSpace:
    """Uniform random poses over a map's free cells (global localization, recovery)."""

    def __init__(self, grid: OccupancyGrid, free_log_odds: float) -> None:
        self.grid = grid
        self.cells = np.flatnonzero(grid.log_odds.ravel() < free_log_odds)
        if self.cells.size == 0:
            raise ValueError("the map has no free cell to localize in")

    def sample(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """``(count, 3)`` poses (m, rad) uniform over the free cells, headings uniform."""
        cells = rng.choice(self.cells, size=count)
        rows, cols = np.divmod(cells, self.grid.width)
        jitter = rng.random((count, 2)) - 0.5
        x, y = self.grid.cell_to_world(cols + jitter[:, 0], rows + jitter[:, 1])
        heading = rng.uniform(-np.pi, np.pi, count)
        return np.column_stack((x, y, heading))


def spread_xy(poses: np.ndarray, weights: np.ndarray) -> float:
    """Weighted position spread (m) of particles (N, 3): ``sqrt(var_x + var_y)``."""
    mean = weights @ poses[:, :2]
    delta = poses[:, :2] - mean
    return float(math.sqrt(max(float(weights @ np.einsum("ij,ij->i", delta, delta)), 0.0)))


def localization_score(hit_fraction: float, spread: float, spread_scale: float) -> float:
    """The localization score in [0, 1]: the scan's hit fraction times a spread factor.

    ``hit_fraction`` is the fraction of beams ending within a tolerance of a wall at the
    reported pose; ``spread`` (m) the particles' position spread. The factor
    ``exp(-spread^2 / (2 spread_scale^2))`` is 1 for a tight cloud and falls to 0 for a cloud
    spread over the map, so a scan that matches by chance scores low while the filter is unsure.
    """
    factor = math.exp(-0.5 * (spread / spread_scale) ** 2)
    return float(min(max(hit_fraction * factor, 0.0), 1.0))


def score_summary(scores: np.ndarray) -> dict[str, float | int | None]:
    """Scans, mean, min, 5th percentile and fraction above 0.8 of per-scan scores (n,)."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.size == 0:
        return {"scans": 0, "score_mean": None, "score_min": None, "score_p5": None,
                "fraction_above_0_8": None}  # fmt: skip
    return {
        "scans": int(scores.size),
        "score_mean": float(scores.mean()),
        "score_min": float(scores.min()),
        "score_p5": float(np.percentile(scores, 5)),
        "fraction_above_0_8": float(np.mean(scores > 0.8)),
    }
