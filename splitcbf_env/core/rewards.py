"""Reward terms as pure functions of one step's outcome (batch-first).

Per robot i, with the weights of :class:`RewardConfig`:

    r_i = target * (targets detected) - energy * |u_i|^2 / v_i^2 * dt
          + task_bonus * (tasks satisfied) - miss_penalty * (deadlines missed)

With ``team = True`` (default) the detection, task and miss terms count the whole team's events
and the energy term is the team mean, so every robot receives the same reward. With
``team = False`` a robot is credited with the targets within its own detection radius and the
tasks it satisfied, pays its own energy, and every robot pays for a missed deadline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..types import FloatArray
from .barriers import sq_norm
from .world import Events, World, WorldState

__all__ = ["RewardConfig", "rewards"]


@dataclass(frozen=True, slots=True)
class RewardConfig:
    """Weights of the reward terms (all finite and >= 0)."""

    target: float = 1.0
    energy: float = 0.01
    task_bonus: float = 10.0
    miss_penalty: float = 10.0
    team: bool = True

    def __post_init__(self) -> None:
        for name in ("target", "energy", "task_bonus", "miss_penalty"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not (math.isfinite(value) and value >= 0)
            ):
                raise ValueError(f"RewardConfig.{name} must be finite and >= 0, got {value!r}")
        if not isinstance(self.team, bool):
            raise TypeError(f"RewardConfig.team must be a bool, got {self.team!r}")


def rewards(
    world: World, new_state: WorldState, u: FloatArray, events: Events, cfg: RewardConfig
) -> FloatArray:
    """Per-robot rewards ``(B, N)`` for one step that applied ``u`` ``(B, N, 2)``."""
    energy = sq_norm(u) / world.v_max**2 * world.dt
    missed = np.sum(events.missed, axis=-1).astype(np.float64)
    if cfg.team:
        gain = (
            cfg.target * np.sum(events.detected, axis=-1)
            + cfg.task_bonus * np.sum(events.satisfied, axis=-1)
            - cfg.miss_penalty * missed
        )
        return np.broadcast_to(
            (gain - cfg.energy * energy.mean(axis=-1))[:, None], energy.shape
        ).copy()
    diff = new_state.x[:, :, None, :] - world.targets[None, None]
    near = sq_norm(diff) <= world.scenario.sensing.detection_radius**2
    found = np.sum(near & events.detected[:, None, :], axis=-1)
    n = world.n_robots
    by = np.where(events.satisfied, new_state.satisfied_by, -1)
    solved = np.sum(by[:, :, None] == np.arange(n)[None, None, :], axis=1)
    return (
        cfg.target * found
        + cfg.task_bonus * solved
        - cfg.energy * energy
        - cfg.miss_penalty * missed[:, None]
    )
