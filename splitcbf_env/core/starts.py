"""Seeded perturbation of a scenario's start positions (``randomize``), by bounded rejection."""

from __future__ import annotations

import numpy as np

from ..types import FloatArray
from .world import World

__all__ = ["random_start"]

_TRIES = 1000


def _valid(world: World, x: FloatArray) -> bool:
    """No overlap at t = 0 of the filtered discs (radius + look-ahead about each filtered point,
    which contain the bodies; docs/dynamics.md), none touches a wall, and the robots start in
    the connectivity region."""
    p = world.control_points(x[None], world.heading0[None])[0]
    reach = world.radius + world.lookahead
    gap = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(x)) * 1e9
    if np.any(gap < reach[:, None] + reach[None] + 1e-6):
        return False
    d_obs = np.linalg.norm(p[:, None] - world.obstacle_centers(np.zeros(1)), axis=-1)
    if np.any(d_obs <= reach[:, None] + world.obstacle_radius[None]):
        return False
    if np.any(world.wall_gaps(p[None], reach) <= 0.0):
        return False
    conn = world.scenario.connectivity
    return conn is None or bool(np.all(np.linalg.norm(x - conn.center, axis=-1) < conn.radius))


def random_start(world: World, rng: np.random.Generator, radius: float) -> FloatArray:
    """Starts moved uniformly within ``radius`` of the scenario's, never overlapping anything.

    Raises ``RuntimeError`` after 1000 rejected draws rather than accept an invalid start.
    """
    x0 = world.x0
    if radius == 0.0:
        return x0.copy()
    for _ in range(_TRIES):
        ang = rng.uniform(0, 2 * np.pi, len(x0))
        rad = radius * np.sqrt(rng.uniform(0, 1, len(x0)))
        x = x0 + rad[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        if _valid(world, x):
            return x
    raise RuntimeError(
        f"no valid randomized start in {_TRIES} draws (randomize={radius}); lower randomize"
    )
