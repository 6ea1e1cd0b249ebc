"""The pure CBF baseline: the paper's controller (eq. 13 with dH/dx) through the env's filter."""

from __future__ import annotations

from typing import Any

import numpy as np

from splitcbf_env.core.nominal import coverage_velocity

from .base import EnvPolicy

__all__ = ["CBFBaseline"]


class CBFBaseline(EnvPolicy):
    """Proposes the paper's coverage term p3 dH/dx / (2 p1) in ``coverage`` action mode.

    dH/dx over the sensed, undetected targets comes from ``info["coverage_grad"]``; the env adds
    the deadline term and filters (eq. 19), which reproduces ``splitcbf simulate``. Actions are
    float64 (the env accepts them) so nothing is lost to float32 rounding.
    """

    def __init__(self, env: Any) -> None:
        """Bind to an env's scenario; the env must be in ``coverage`` action mode."""
        super().__init__(env)
        if self.env.action_mode != "coverage":
            raise ValueError("CBFBaseline needs action_mode='coverage'")
        self.world = self.env.world
        self.agents = list(self.env.possible_agents)

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, np.ndarray]:
        """Coverage velocity in units of v_max for every live agent."""
        out = {}
        for agent in observations:
            i = self.agents.index(agent)
            grad = np.asarray(infos[agent]["coverage_grad"], dtype=np.float64)
            velocity = coverage_velocity(self.world, grad[None, None])[0, 0]
            out[agent] = velocity / self.world.v_max[i]
        return out
