"""Go to the nearest pending task at full speed (a ``velocity``-mode nominal policy)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .base import EnvPolicy

__all__ = ["NearestTaskPolicy", "unit_towards_nearest"]


def unit_towards_nearest(rel: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Unit vectors ``(B, N, 2)`` towards the nearest present entry of ``rel`` ``(B, N, K, 2)``.

    Zero where no entry is present or the nearest one is at distance 0; ties go to the first.
    """
    dist = np.where(present, np.linalg.norm(rel, axis=-1), np.inf)
    k = np.argmin(dist, axis=-1)
    near = np.take_along_axis(rel, k[..., None, None], axis=-2)[..., 0, :]
    d = np.take_along_axis(dist, k[..., None], axis=-1)
    ok = np.isfinite(d) & (d > 0.0)
    return np.where(ok, near / np.where(ok, d, 1.0), 0.0)


class NearestTaskPolicy(EnvPolicy):
    """Reads each task's relative position and satisfied flag from the observation by name."""

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Unit vector towards the nearest unsatisfied task, zero when none is left."""
        obs = np.asarray(obs, dtype=np.float64)
        tasks = self.layout.group(obs, "tasks")
        pending = self.layout.field(obs, "tasks", "satisfied") < 0.5
        return unit_towards_nearest(tasks[..., :2], pending)
