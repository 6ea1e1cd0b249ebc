"""Seeded uniform random actions in [-1, 1]^2."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["RandomPolicy"]


class RandomPolicy:
    """Draws every robot's action from one seeded generator (copy-major, then robot order)."""

    def __init__(self, seed: int | None = 0) -> None:
        """``seed`` seeds the first episode; ``reset(seed)`` reseeds."""
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        """Reseed when a seed is given."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Uniform actions ``(B, N, 2)``, float32 like a learned policy's."""
        return self._rng.uniform(-1, 1, (*obs.shape[:2], 2)).astype(np.float32)
