"""Near pairs of robots through a uniform grid, so pairwise work costs about N, not N^2.

Robot-robot rows, collision counts and the teammate slots only ever need the pairs within a
cutoff (the sensing range plus a radius, docs/model.md §4): :func:`near_pairs` finds them by
sorting the robots into square cells of the cutoff's size and comparing each robot with the
robots of its own and the eight adjacent cells. The pairs it returns are a superset of those
within the cutoff (a relative margin of 1e-9); callers recompute every quantity on them with the
dense formulas, so the grid path gives the same numbers as the dense one. It is used from
:data:`GRID_MIN_ROBOTS` robots on, where it pays off.
"""

from __future__ import annotations

import numpy as np

from ..types import FloatArray, IntArray
from .compiled import kernel

__all__ = ["GRID_MIN_ROBOTS", "near_pairs", "use_grid"]

GRID_MIN_ROBOTS = 64
"""From this many robots on, pairwise quantities go through :func:`near_pairs`."""

_MARGIN = 1e-9  # relative widening of the cutoff: the pairs are a superset of the exact ones


def use_grid(x: FloatArray) -> bool:
    """Whether pairwise work on positions ``(B, N, 2)`` goes through the grid.

    From :data:`GRID_MIN_ROBOTS` robots on, with every position finite (the dense path keeps
    NaN handling as it is).
    """
    return x.shape[1] >= GRID_MIN_ROBOTS and bool(np.all(np.isfinite(x)))


@kernel()
def _first_at_least(a: IntArray, v: int) -> int:
    """Index of the first entry of the sorted ``a`` that is >= ``v`` (binary search)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@kernel()
def _visit(
    x: FloatArray, order: IntArray, keys: IntArray, ny: int, reach2: float, env: int, out: IntArray
) -> int:
    """Visit each robot's 3 x 3 cells; count its near pairs and write them if ``out`` has rows.

    ``order`` sorts the robots by cell key ``keys`` (row-major, ``ny`` cells a column).
    """
    sorted_keys = keys[order]
    count = 0
    for i in range(x.shape[0]):
        for dx in range(-1, 2):
            # the cells (cx + dx, cy - 1 .. cy + 1) are consecutive keys: one run of the sort
            low = keys[i] + dx * ny - 1
            s = _first_at_least(sorted_keys, low)
            while s < sorted_keys.shape[0] and sorted_keys[s] <= low + 2:
                j = order[s]
                ex, ey = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
                if j != i and ex * ex + ey * ey <= reach2:
                    if out.shape[0] > 0:
                        out[count, 0], out[count, 1], out[count, 2] = env, i, j
                    count += 1
                s += 1
    return count


@kernel()
def _cells(x: FloatArray, cell: float) -> tuple[IntArray, np.ndarray, int]:
    """Cell keys of one environment's robots, their sorting order and the cells per column."""
    cx = np.floor((x[:, 0] - np.min(x[:, 0])) / cell).astype(np.int64)
    cy = np.floor((x[:, 1] - np.min(x[:, 1])) / cell).astype(np.int64)
    ny = int(np.max(cy)) + 3
    keys = (cx + 1) * ny + cy + 1  # a ring of empty cells around the occupied ones
    return keys, np.argsort(keys, kind="mergesort"), ny


@kernel()
def _pairs(x: FloatArray, cutoff: float) -> IntArray:
    """Rows (env, i, j), i != j, of the pairs within ``cutoff`` (plus the margin), unsorted."""
    reach = cutoff * (1.0 + _MARGIN)
    cell = 1.01 * reach  # cells at least as large as the reach: 3 x 3 cells hold every pair
    empty = np.empty((0, 3), dtype=np.int64)
    counts = np.empty(x.shape[0], dtype=np.int64)
    for e in range(x.shape[0]):
        keys, order, ny = _cells(x[e], cell)
        counts[e] = _visit(x[e], order, keys, ny, reach * reach, e, empty)
    out = np.empty((np.sum(counts), 3), dtype=np.int64)
    start = 0
    for e in range(x.shape[0]):
        keys, order, ny = _cells(x[e], cell)
        _visit(x[e], order, keys, ny, reach * reach, e, out[start : start + counts[e]])
        start += counts[e]
    return out


def near_pairs(x: FloatArray, cutoff: float) -> tuple[IntArray, IntArray, IntArray]:
    """Environment, robot and neighbour indices ``(P,)`` of the pairs within ``cutoff``.

    ``x`` is ``(B, N, 2)`` (finite, N >= 1). Every ordered pair (i, j), i != j, with
    ``|x_i - x_j| <= cutoff`` is listed (and possibly pairs up to a relative 1e-9 beyond); the
    lists are sorted by environment, then robot, then neighbour.
    """
    rows = _pairs(np.ascontiguousarray(x, dtype=np.float64), float(cutoff))
    order = np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0]))
    return rows[order, 0], rows[order, 1], rows[order, 2]
