"""Go to the nearest pending task at full speed (a ``velocity``-mode nominal policy)."""

from __future__ import annotations

from typing import Any

import numpy as np

from splitcbf_env.core.observations import observation_slices

from .base import EnvPolicy

__all__ = ["NearestTaskPolicy"]


class NearestTaskPolicy(EnvPolicy):
    """Reads each task's relative position and satisfied flag from the observation."""

    def __init__(self, env: Any) -> None:
        """Bind to an env's observation layout."""
        super().__init__(env)
        self.tasks = observation_slices(self.env.world, self.env.obs_config)["tasks"]
        self.n_tasks = self.env.world.n_tasks

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, np.ndarray]:
        """Unit vector towards the nearest unsatisfied task, zero when none is left."""
        out = {}
        for agent, obs in observations.items():
            per = np.asarray(obs[self.tasks], dtype=np.float64).reshape(self.n_tasks, 6)
            pending = per[:, 4] < 0.5
            dist = np.where(pending, np.linalg.norm(per[:, :2], axis=-1), np.inf)
            m = int(np.argmin(dist))
            if not np.isfinite(dist[m]) or dist[m] == 0.0:
                out[agent] = np.zeros(2)
            else:
                out[agent] = per[m, :2] / dist[m]
        return out
