"""The frontier baseline: no target knowledge, each robot heads for an uncovered cell of its grid."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from splitcbf_env.core.search import cell_centers

from .base import EnvPolicy, core_env
from .oracle import head_for

__all__ = ["FrontierPolicy"]


class FrontierPolicy(EnvPolicy):
    """A ``velocity``-mode search baseline over the team's coverage memory (docs/model.md §9.5).

    It reads each robot's coverage grid from the env's state (``WorldState.covered``: what it
    and the teammates it hears have sensed), never the targets: each robot heads at full speed
    for the nearest cell centre its grid has not covered, not taken by a closer teammate
    (greedy, :func:`~.oracle.greedy_assignment`). A robot left without one proposes the CBF
    baseline's deadline term, a failed robot zero; the filter keeps every deadline.
    """

    def __init__(self, env: Any) -> None:
        """Bind to an env (its state keeps the coverage grids)."""
        super().__init__(env)
        self.core = core_env(env)
        self.cells = cell_centers(self.world)

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Unit vectors towards the assigned cells ``(B, N, 2)``, float64."""
        state = self.core.state
        cells = np.broadcast_to(self.cells, (state.x.shape[0], *self.cells.shape))
        return head_for(self.world, state, cells, ~state.covered)
