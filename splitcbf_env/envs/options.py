"""Validated options shared by the PettingZoo env and the vectorized env."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.observations import ObservationConfig
from ..core.rewards import RewardConfig
from ..engine import Backend
from .actions import ACTION_MODES

__all__ = ["EnvOptions", "check_max_cycles"]


def check_max_cycles(value: object) -> int:
    """``value`` as a positive int, or a ``ValueError`` naming ``max_cycles``."""
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"max_cycles must be a positive int, got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class EnvOptions:
    """Everything but the scenario, the horizon and rendering (see the env docstring)."""

    action_mode: str = "coverage"
    safety_filter: bool = True
    backend: Backend = "exact"
    solver: str = "osqp"
    randomize: float = 0.0
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if self.backend not in ("exact", "qpsolvers"):
            raise ValueError(f"backend must be 'exact' or 'qpsolvers', got {self.backend!r}")
        if not isinstance(self.safety_filter, bool):
            raise TypeError(f"safety_filter must be a bool, got {self.safety_filter!r}")
        r = self.randomize
        if isinstance(r, bool) or not isinstance(r, int | float) or not math.isfinite(r) or r < 0:
            raise ValueError(f"randomize must be a finite number >= 0, got {r!r}")
        if not isinstance(self.observation, ObservationConfig):
            raise TypeError("observation must be an ObservationConfig")
        if not isinstance(self.reward, RewardConfig):
            raise TypeError("reward must be a RewardConfig")
