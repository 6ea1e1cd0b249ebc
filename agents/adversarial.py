"""Adversarial nominal policy: full speed at the nearest sensed obstacle or teammate."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .base import EnvPolicy
from .nearest import unit_towards_nearest

__all__ = ["AdversarialPolicy"]


class AdversarialPolicy(EnvPolicy):
    """A ``velocity``-mode policy that tries to crash: used to show the filter holds."""

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Unit vector towards the closest present teammate or obstacle (teammates first on ties)."""
        obs = np.asarray(obs, dtype=np.float64)
        lay = self.layout
        rel = np.concatenate(
            [lay.group(obs, "teammates")[..., :2], lay.group(obs, "obstacles")[..., :2]], axis=-2
        )
        present = np.concatenate(
            [lay.field(obs, "teammates", "present"), lay.field(obs, "obstacles", "present")],
            axis=-1,
        )
        return unit_towards_nearest(rel, present > 0.5)
