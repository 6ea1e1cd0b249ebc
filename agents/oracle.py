"""The oracle baseline: every robot knows every target (it cheats) and heads for one greedily."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from splitcbf_env.core.nominal import deadline_pull
from splitcbf_env.core.world import World, WorldState

from .base import EnvPolicy, core_env

__all__ = ["OraclePolicy", "greedy_assignment", "head_for"]


def greedy_assignment(dist: np.ndarray) -> np.ndarray:
    """The target of every robot ``(B, N)`` (-1: none) for distances ``dist`` ``(B, N, T)``.

    Greedy: the closest (robot, target) pair of a copy is matched first, then the closest of
    the rest, and so on; ``inf`` marks pairs that cannot match. Ties go to the lower robot, then
    target, index.
    """
    dist = np.array(dist, dtype=np.float64)
    batch, n, t = dist.shape
    target = np.full((batch, n), -1)
    rows = np.arange(batch)
    for _ in range(min(n, t)):
        flat = np.argmin(dist.reshape(batch, -1), axis=-1)
        i, j = np.divmod(flat, t)
        ok = np.isfinite(dist[rows, i, j])
        target[rows[ok], i[ok]] = j[ok]
        dist[rows[ok], i[ok], :] = np.inf
        dist[rows[ok], :, j[ok]] = np.inf
    return target


def head_for(world: World, state: WorldState, goals: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Unit vectors ``(B, N, 2)`` towards the goals ``(B, P, 2)`` matched greedily to the robots
    (:func:`greedy_assignment` over the pairs ``free`` ``(B, N, P)`` allows).

    A robot left without a goal proposes the CBF baseline's deadline term (eq. 13's p2 term,
    clipped to [-1, 1]); a failed robot gets no goal and proposes zero.
    """
    pull = np.clip(deadline_pull(world, state) / world.v_max[None, :, None], -1, 1)
    rest = np.where(state.failed[..., None], 0.0, pull)
    if not goals.shape[1]:
        return rest
    rel = goals[:, None, :, :] - state.x[:, :, None, :]
    dist = np.linalg.norm(rel, axis=-1)
    choice = greedy_assignment(np.where(free & ~state.failed[:, :, None], dist, np.inf))
    j = np.maximum(choice, 0)[..., None, None]
    towards = np.take_along_axis(rel, j, axis=2)[:, :, 0, :]
    d = np.take_along_axis(dist, j[..., 0], axis=2)
    head = towards / np.where(d > 0.0, d, 1.0)
    return np.where(choice[..., None] >= 0, head, rest)


class OraclePolicy(EnvPolicy):
    """A ``velocity``-mode upper reference: full speed to a target nobody has detected yet.

    It reads the env's true state (every copy's target positions and whether they were
    detected), not the observation, and assigns the targets greedily (:func:`greedy_assignment`): each robot heads
    for the nearest undetected target not taken by a closer teammate. A robot left without one
    (all detected, or all taken) proposes the CBF baseline's deadline term (eq. 13's p2 term,
    clipped to [-1, 1]); a failed robot proposes zero. The filter keeps every deadline either way.
    """

    def __init__(self, env: Any) -> None:
        """Bind to any of the project's envs (the oracle reads its state at every call)."""
        super().__init__(env)
        self.core = core_env(env)

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Unit vectors towards the assigned targets ``(B, N, 2)``, float64."""
        state = self.core.state
        return head_for(self.world, state, state.targets, ~state.detected[:, None, :])
