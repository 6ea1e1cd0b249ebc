"""Adversarial nominal policy: full speed at the nearest sensed obstacle or teammate."""

from __future__ import annotations

from typing import Any

import numpy as np

from splitcbf_env.core.observations import observation_slices

from .base import EnvPolicy

__all__ = ["AdversarialPolicy"]


class AdversarialPolicy(EnvPolicy):
    """A ``velocity``-mode policy that tries to crash: used to show the filter holds."""

    def __init__(self, env: Any) -> None:
        """Bind to an env's observation layout."""
        super().__init__(env)
        sl = observation_slices(self.env.world, self.env.obs_config)
        self.mates, self.obstacles = sl["teammates"], sl["obstacles"]

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, np.ndarray]:
        """Unit vector towards the closest present obstacle or teammate."""
        out = {}
        for agent, obs in observations.items():
            mates = np.asarray(obs[self.mates], dtype=np.float64).reshape(-1, 3)
            obst = np.asarray(obs[self.obstacles], dtype=np.float64).reshape(-1, 4)
            cands = [m[:2] for m in mates if m[2] > 0.5] + [o[:2] for o in obst if o[3] > 0.5]
            if not cands:
                out[agent] = np.zeros(2)
                continue
            near = min(cands, key=lambda c: float(np.linalg.norm(c)))
            norm = float(np.linalg.norm(near))
            out[agent] = near / norm if norm > 0 else np.zeros(2)
        return out
