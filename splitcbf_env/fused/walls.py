"""The wall barrier, compiled: one entry of the filter's barrier-kind table (docs/model.md §9.6).

A wall is the segment from a to b. Robot i's barrier is

    h = d(p, [a, b])^2 - (rho + l)^2,    dh/dp = 2 (p - c),    dh/dt = 0,

with c the closest point of the segment to the control point p (:func:`closest`). The squared
distance to a convex set is continuously differentiable everywhere with this gradient; at d = 0
(p on the wall, a penetration already) the gradient vanishes, the row reads 0 <= kappa(h) < 0 and
the solver relaxes it. A wall is sensed like an obstacle: while its distance from the robot's
centre is within the sensing range.
"""

from __future__ import annotations

import math
from typing import Any

from ..core.compiled import kernel
from ..core.segments import closest_point
from ..safety.problem import RowKind
from .layout import Consts, State

__all__ = ["closest", "wall_count", "wall_distance", "wall_jet"]

closest = kernel(error_model="numpy")(closest_point)  # core/segments.py

_LEVEL_WALL = RowKind.WALL.level


@kernel(error_model="numpy")
def wall_distance(c: Consts, w: int, px: float, py: float) -> float:
    """The distance from (px, py) to wall ``w``."""
    a, b = c.wall_start[w], c.wall_end[w]
    cx, cy = closest(px, py, a[0], a[1], b[0], b[1])
    return math.sqrt((px - cx) * (px - cx) + (py - cy) * (py - cy))


@kernel(error_model="numpy")
def wall_count(c: Consts, s: State, e: int, i: int, ctx: Any) -> int:
    """The candidate walls of robot ``i``: every wall (W)."""
    return c.wall_start.shape[0]


@kernel(error_model="numpy")
def wall_jet(
    c: Consts, s: State, e: int, i: int, q: int, ctx: Any
) -> tuple[bool, float, float, float, float, float, float, int, int]:
    """Wall ``q``'s barrier at robot ``i``'s control point ``ctx.p[i]`` (module docstring):
    (sensed, h, dh/dpx, dh/dpy, dh/dt, share 1, weight 1, level of an obstacle, q)."""
    x, p = s.x[e], ctx.p
    if not wall_distance(c, q, x[i, 0], x[i, 1]) <= c.sense:
        return False, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, _LEVEL_WALL, q
    a, b = c.wall_start[q], c.wall_end[q]
    cx, cy = closest(p[i, 0], p[i, 1], a[0], a[1], b[0], b[1])
    dx, dy = p[i, 0] - cx, p[i, 1] - cy
    reach = c.radius[i] + c.lookahead[i]
    h = dx * dx + dy * dy - reach * reach
    return True, h, 2.0 * dx, 2.0 * dy, 0.0, 1.0, 1.0, _LEVEL_WALL, q
