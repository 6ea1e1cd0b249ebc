"""Validated options of the batched environment (and so of every adapter over it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..config import check_randomize
from ..core.observations import ObservationConfig
from ..core.rewards import RewardConfig
from ..safety.backend import FilterBackend
from .actions import ACTION_MODES

__all__ = ["EnvOptions", "check_max_cycles"]


def check_max_cycles(value: object) -> int:
    """``value`` as a positive int, or a ``ValueError`` naming ``max_cycles``."""
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise ValueError(f"max_cycles must be a positive int, got {value!r}")
    return value


@dataclass(frozen=True, slots=True)
class EnvOptions:
    """Everything but the scenario, the batch size, the horizon and rendering.

    ``backend`` may be given as a name (``"exact"``, ``"qpsolvers"``, ``"off"``); it is stored
    as a :class:`~splitcbf_env.safety.backend.FilterBackend`.
    ``randomize_targets`` draws every copy's targets at each reset (docs/model.md §9.5).
    """

    action_mode: str = "coverage"
    backend: FilterBackend = field(default_factory=FilterBackend)
    randomize: float = 0.0
    failure_rate: float = 0.0
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    randomize_targets: bool = False

    def __post_init__(self) -> None:
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        object.__setattr__(self, "backend", FilterBackend.coerce(self.backend))
        object.__setattr__(self, "randomize", check_randomize(self.randomize))
        f = self.failure_rate
        if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f) or f < 0:
            raise ValueError(f"failure_rate must be a finite number >= 0, got {f!r}")
        if not isinstance(self.observation, ObservationConfig):
            raise TypeError("observation must be an ObservationConfig")
        if not isinstance(self.reward, RewardConfig):
            raise TypeError("reward must be a RewardConfig")
        if not isinstance(self.randomize_targets, bool):
            raise TypeError(f"randomize_targets must be a bool, got {self.randomize_targets!r}")
