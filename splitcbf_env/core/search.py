"""The search map: its bounds, the coverage grid's cells and random target layouts (docs/model.md §9.5).

The map is the smallest axis-aligned box holding every start, task disc, obstacle disc (at
t = 0) and target of the scenario. The coverage grid splits it into ``ceil(width / range)`` by
``ceil(height / range)`` equal cells (``range``: the sensing range), so a robot's sensing disc
covers the centres of the cells around it. ``randomize_targets`` draws every target uniformly
over the map, outside obstacles and task discs and inside the connectivity disc.
"""

from __future__ import annotations

import math

import numpy as np

from ..types import FloatArray
from .world import World

__all__ = ["cell_centers", "draw_targets", "map_bounds"]

_TRIES = 1000


def map_bounds(world: World) -> tuple[FloatArray, FloatArray]:
    """The map's lower and upper corners ``(2,)`` each (module docstring)."""
    discs = [
        (world.x0, world.radius),
        (world.task_center, world.task_radius),
        (world.obstacle_center, world.obstacle_radius),
        (world.targets, np.zeros(len(world.targets))),
    ]
    lo = np.min([np.min(c - r[:, None], axis=0) for c, r in discs if len(r)], axis=0)
    hi = np.max([np.max(c + r[:, None], axis=0) for c, r in discs if len(r)], axis=0)
    return lo, hi


def cell_centers(world: World) -> FloatArray:
    """The coverage grid's cell centres ``(G, 2)``, row by row from the lower corner; none
    (G = 0) in a world without targets: there is nothing to search, and every robot's grid
    would cost N x G cells (a 10,000-robot ring's map has 2.5 million)."""
    if not len(world.targets):
        return np.zeros((0, 2))
    lo, hi = map_bounds(world)
    side = world.scenario.sensing.range
    nx, ny = (max(1, math.ceil(float(w) / side)) for w in hi - lo)
    gx = lo[0] + (np.arange(nx) + 0.5) * (hi[0] - lo[0]) / nx
    gy = lo[1] + (np.arange(ny) + 0.5) * (hi[1] - lo[1]) / ny
    return np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)


def _free(world: World, p: FloatArray) -> bool:
    """``p`` lies outside every obstacle (at t = 0) and task disc, inside the connectivity disc."""
    for centre, radius in (
        (world.obstacle_center, world.obstacle_radius),
        (world.task_center, world.task_radius),
    ):
        if np.any(np.linalg.norm(centre - p, axis=-1) <= radius):
            return False
    conn = world.scenario.connectivity
    return conn is None or float(np.linalg.norm(p - np.asarray(conn.center))) < conn.radius


def draw_targets(world: World, rng: np.random.Generator) -> FloatArray:
    """A random layout of the scenario's targets ``(T, 2)`` (module docstring), by rejection.

    Raises ``RuntimeError`` after 1000 rejected draws for one target.
    """
    lo, hi = map_bounds(world)
    out = np.empty_like(world.targets)
    for q in range(len(out)):
        for _ in range(_TRIES):
            p = rng.uniform(lo, hi)
            if _free(world, p):
                out[q] = p
                break
        else:
            raise RuntimeError(f"no free target position in {_TRIES} draws (randomize_targets)")
    return out
