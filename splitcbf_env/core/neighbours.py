"""Near pairs of robots through a uniform grid, so pairwise work costs about N, not N^2.

Robot-robot rows, collision counts and the teammate slots only ever need the pairs within a
cutoff (the sensing range plus a radius, docs/model.md §4): :func:`near_pairs` finds them with
the compiled step's cell lists (:func:`splitcbf_env.fused.grid.neighbours`, one copy at a time).
The pairs it returns are a superset of those within the cutoff (a relative margin of 1e-9);
callers recompute every quantity on them with the dense formulas, so the grid path gives the
same numbers as the dense one. The numpy engine uses it from :data:`GRID_MIN_ROBOTS` robots on,
where it pays off.
"""

from __future__ import annotations

import numpy as np

from ..fused.grid import neighbours
from ..types import FloatArray, IntArray
from .compiled import kernel

__all__ = ["GRID_MIN_ROBOTS", "near_pairs", "use_grid"]

GRID_MIN_ROBOTS = 64
"""From this many robots on, the numpy engine's pairwise quantities go through :func:`near_pairs`."""


def use_grid(x: FloatArray) -> bool:
    """Whether pairwise work on positions ``(B, N, 2)`` goes through the grid.

    From :data:`GRID_MIN_ROBOTS` robots on, with every position finite (the dense path keeps
    NaN handling as it is).
    """
    return x.shape[1] >= GRID_MIN_ROBOTS and bool(np.all(np.isfinite(x)))


@kernel()
def _pairs(x: FloatArray, cutoff: float) -> IntArray:
    """Rows (env, i, j), i != j, of the pairs within ``cutoff`` (plus the margin), sorted."""
    lists = []
    total = 0
    for e in range(x.shape[0]):
        start, nbr = neighbours(x[e], cutoff)
        lists.append((start, nbr))
        total += nbr.shape[0]
    out = np.empty((total, 3), dtype=np.int64)
    row = 0
    for e in range(x.shape[0]):
        start, nbr = lists[e]
        for i in range(x.shape[1]):
            for q in range(start[i], start[i + 1]):
                out[row, 0], out[row, 1], out[row, 2] = e, i, nbr[q]
                row += 1
    return out


def near_pairs(x: FloatArray, cutoff: float) -> tuple[IntArray, IntArray, IntArray]:
    """Environment, robot and neighbour indices ``(P,)`` of the pairs within ``cutoff``.

    ``x`` is ``(B, N, 2)`` (finite, N >= 1). Every ordered pair (i, j), i != j, with
    ``|x_i - x_j| <= cutoff`` is listed (and possibly pairs up to a relative 1e-9 beyond); the
    lists are sorted by environment, then robot, then neighbour.
    """
    rows = _pairs(np.ascontiguousarray(x, dtype=np.float64), float(cutoff))
    return rows[:, 0], rows[:, 1], rows[:, 2]
