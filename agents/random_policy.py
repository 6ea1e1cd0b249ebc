"""Seeded uniform random actions in [-1, 1]^2."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["RandomPolicy"]


class RandomPolicy:
    """Draws every agent's action from its own seeded generator stream."""

    def __init__(self, seed: int | None = 0) -> None:
        """``seed`` seeds the first episode; ``reset(seed)`` reseeds."""
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        """Reseed when a seed is given."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, np.ndarray]:
        """Uniform actions, float32 like a learned policy's."""
        return {a: self._rng.uniform(-1, 1, 2).astype(np.float32) for a in sorted(observations)}
