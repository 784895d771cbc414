"""Random draws in blocks: one numpy call per reading is slow at 100 Hz."""

from __future__ import annotations

import numpy as np


class NormalDraws:
    """Standard normal draws from ``rng`` in blocks (one call per reading is slow)."""

    def __init__(self, rng: np.random.Generator, block: int = 4096) -> None:
        self.rng = rng
        self.block = block
        self._values = rng.standard_normal(block)
        self._next = 0

    def take(self) -> float:
        if self._next >= self.block:
            self._values = self.rng.standard_normal(self.block)
            self._next = 0
        self._next += 1
        return float(self._values[self._next - 1])
