"""The paper's cost-based reference velocity (eq. 13, docs/model.md §5).

Minimising J_i(u) = p1 |u|^2 + p2 (-h'_{m,i}) + p3 (-a^T u) without constraints gives
u* = (p3 a - p2 sum_m alpha_{m,i} n_m / v) / (2 p1); eq. 19 projects u* onto the safe set.
"""

from __future__ import annotations

import numpy as np

from ..types import FloatArray
from .coverage import coverage, visible_targets
from .world import World, WorldState

__all__ = ["cost_reference", "coverage_gradient", "coverage_velocity", "deadline_pull"]


def coverage_gradient(world: World, state: WorldState) -> FloatArray:
    """dH/dx ``(B, N, 2)`` over the targets each robot senses and nobody has detected."""
    sensing = world.scenario.sensing
    weights = visible_targets(state.x, world.targets, state.detected, sensing.range)
    return coverage(state.x, world.targets, weights, sensing.sigma)[1]


def deadline_pull(world: World, state: WorldState) -> FloatArray:
    """The deadline term of u*: ``-p2 sum_m alpha_{m,i} n_m / (2 p1 v)`` ``(B, N, 2)``.

    n and v are eq. 6's at the filtered point (a unicycle's look-ahead point, docs/dynamics.md).
    """
    ctrl = world.scenario.controller
    _, unit = world.deadline_at(state)
    alpha = np.where(state.pending[:, :, None], state.alpha, 0.0)
    pull = np.sum(alpha[..., None] * unit, axis=1) / world.speed[:, None]
    return -ctrl.p2 * pull / (2.0 * ctrl.p1)


def coverage_velocity(world: World, a: FloatArray) -> FloatArray:
    """The coverage term of u*: ``p3 a / (2 p1)`` for coverage vectors ``a`` ``(B, N, 2)``."""
    ctrl = world.scenario.controller
    return ctrl.p3 * a / (2.0 * ctrl.p1)


def cost_reference(world: World, state: WorldState, a: FloatArray) -> FloatArray:
    """u* of eq. 13 for coverage vectors ``a`` ``(B, N, 2)``; pending tasks only."""
    return coverage_velocity(world, a) + deadline_pull(world, state)
