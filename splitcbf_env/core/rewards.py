"""Reward terms as pure functions of one step's outcome (batch-first).

Per robot i, with the weights of :class:`RewardConfig`:

    r_i = target * (targets detected) - energy * |u_i|^2 / v_i^2 * dt
          + task_bonus * (tasks satisfied) - miss_penalty * (deadlines missed)
          + coverage * (coverage-grid cells newly covered)

With ``team = True`` (default) the detection, task and miss terms count the whole team's events
and the energy term is the team mean, so every robot receives the same reward. With
``team = False`` a robot is credited with the targets within its own detection radius and the
tasks it satisfied, pays its own energy, and every robot pays for a missed deadline.

The coverage term counts cells of the coverage grid (:mod:`splitcbf_env.core.search`, docs/model.md
§9.5) whose centres a sensing disc covers at the new positions: with ``team = True`` the cells no
robot's grid held before the step (the team's first visits), with ``team = False`` the cells of
robot i's own disc that its own grid did not hold before the step (``fused/memory.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RewardConfig"]


@dataclass(frozen=True, slots=True)
class RewardConfig:
    """Weights of the reward terms (all finite and >= 0)."""

    target: float = 1.0
    energy: float = 0.01
    task_bonus: float = 10.0
    miss_penalty: float = 10.0
    team: bool = True
    coverage: float = 0.0

    def __post_init__(self) -> None:
        for name in ("target", "energy", "task_bonus", "miss_penalty", "coverage"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (math.isfinite(value) and value >= 0)
            ):
                raise ValueError(f"RewardConfig.{name} must be finite and >= 0, got {value!r}")
        if not isinstance(self.team, bool):
            raise TypeError(f"RewardConfig.team must be a bool, got {self.team!r}")
