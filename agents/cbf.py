"""The pure CBF baseline: the paper's controller (eq. 13 with dH/dx) through the env's filter."""

from __future__ import annotations

from collections.abc import Mapping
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
        if self.action_mode != "coverage":
            raise ValueError("CBFBaseline needs action_mode='coverage'")

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Coverage velocity in units of v_max ``(B, N, 2)``."""
        grad = np.asarray(info["coverage_grad"], dtype=np.float64)
        return coverage_velocity(self.world, grad) / self.world.v_max[None, :, None]
