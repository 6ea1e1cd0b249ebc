"""The wall barrier, compiled: the :class:`Walls` entry of the barrier-kind table
(:data:`.barriers.BARRIERS`, docs/model.md §9.6).

A wall is the segment from a to b. Robot i's barrier is

    h = d(p, [a, b])^2 - (rho + l)^2,    dh/dp = 2 (p - c),    dh/dt = 0,

and, for double integrators' high-order rows (docs/model.md §9.8), h' = 2 (p - c)^T v and
d2 = v^T H v with H = 2 (I - t t^T) beside the segment (t its direction), 2 I past its ends.

with c the closest point of the segment to the control point p (:func:`closest`). The squared
distance to a convex set is continuously differentiable everywhere with this gradient; at d = 0
(p on the wall, a penetration already) the gradient vanishes, the row reads 0 <= kappa(h) < 0 and
the solver relaxes it. A wall is sensed like an obstacle: while its distance from the robot's
centre is within the sensing range.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from ..core.compiled import kernel
from ..core.segments import closest_point
from ..safety.problem import RowKind
from .layout import Consts, State

if TYPE_CHECKING:  # .barriers holds the table: it imports this module
    from .barriers import Context, Jet

__all__ = ["Walls", "closest", "wall_distance"]

closest = kernel(error_model="numpy")(closest_point)  # core/segments.py


@kernel(error_model="numpy")
def wall_distance(c: Consts, w: int, px: float, py: float) -> float:
    """The distance from (px, py) to wall ``w``."""
    a, b = c.wall_start[w], c.wall_end[w]
    cx, cy = closest(px, py, a[0], a[1], b[0], b[1])
    return math.sqrt((px - cx) * (px - cx) + (py - cy) * (py - cy))


class Walls(NamedTuple):
    """Wall segments, sensed from the centre: h = d(p, [a, b])^2 - (rho + l)^2 (module
    docstring), at the obstacles' relaxation level."""

    code: int = int(RowKind.WALL)
    level: int = RowKind.WALL.level

    def candidates(kind, c: Consts, s: State, e: int, i: int, ctx: Context) -> int:
        """Every wall."""
        return c.wall_start.shape[0]

    def most(kind, c: Consts) -> int:
        """Every wall."""
        return c.wall_start.shape[0]

    def jet(kind, c: Consts, s: State, e: int, i: int, q: int, ctx: Context) -> Jet:
        """Wall q, if it is within the sensing range of robot i's centre."""
        x, p = s.x[e], ctx.p
        if not wall_distance(c, q, x[i, 0], x[i, 1]) <= c.sense:
            return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0
        a, b = c.wall_start[q], c.wall_end[q]
        cx, cy = closest(p[i, 0], p[i, 1], a[0], a[1], b[0], b[1])
        dx, dy = p[i, 0] - cx, p[i, 1] - cy
        reach = c.reach[i]
        h = dx * dx + dy * dy - reach * reach
        vx, vy = s.v[e, i, 0], s.v[e, i, 1]
        d1, d2 = 2.0 * (dx * vx + dy * vy), 2.0 * (vx * vx + vy * vy)
        tx, ty = b[0] - a[0], b[1] - a[1]
        along = ((p[i, 0] - a[0]) * tx + (p[i, 1] - a[1]) * ty) / (tx * tx + ty * ty)
        if 0.0 < along < 1.0:  # beside the segment: H = 2 (I - t t^T), t its unit direction
            tv = (tx * vx + ty * vy) / math.sqrt(tx * tx + ty * ty)
            d2 -= 2.0 * tv * tv
        return True, h, 2.0 * dx, 2.0 * dy, 0.0, d1, d2, 1.0, 1.0, kind.level, q
