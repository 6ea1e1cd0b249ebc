"""Cell lists inside the compiled kernels: the pairs within a reach in about N work, not N^2.

Every pairwise loop of the step (robot-robot rows, contacts, links, teammate slots) only needs
the pairs within some reach (docs/model.md §4, §9.2): :func:`build` sorts the robots of one copy
into square cells at least that reach wide (cell keys row-major, the robots of a cell in index
order), :func:`neighbours` (:func:`within` of given cells) lists every robot's neighbours within the
reach (a relative margin of 1e-9: a superset, the callers test their own conditions on it) in
ascending index order, the order of the dense loops it replaces, and :func:`ring` walks the cells at a given Chebyshev
distance for searches without a reach (the nearest teammates). Robots with a non-finite position
are in no cell: no finite reach holds a pair with one of them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.compiled import kernel
from ..types import FloatArray, IntArray

__all__ = [
    "DENSE_MAX",
    "MARGIN",
    "Grid",
    "Near",
    "build",
    "neighbourhood",
    "neighbours",
    "ring",
    "within",
]

MARGIN = 1e-9
"""Relative widening of a reach: the pairs listed are a superset of those within it."""

DENSE_MAX = 16
"""Teams up to this size are listed pair by pair (cells cost more than they save)."""

_MAX_CELLS = 1 << 20  # cells per axis at most (coarser cells for very spread teams)
_OUTSIDE = -1  # the key of a robot with a non-finite position


class Grid(NamedTuple):
    """One copy's robots sorted into square cells of side ``cell`` (``nx`` by ``ny`` cells)."""

    keys: IntArray  # (N,) cell key cx * ny + cy (_OUTSIDE: no cell)
    order: IntArray  # (N,) robots by key, ties by index
    sorted_keys: IntArray  # (N,) keys[order]
    nx: int
    ny: int
    cell: float


class Near(NamedTuple):
    """One copy's cells and neighbour lists within a reach (:func:`neighbourhood`), built once
    and read by several kernels of a step."""

    grid: Grid
    start: IntArray  # (N + 1,) CSR offsets of :func:`within`
    nbr: IntArray
    reach: float


@kernel()
def _first_at_least(a: np.ndarray, v: float) -> int:
    """Index of the first entry of the ascending ``a`` (keys or coordinates) that is >= ``v``
    (binary search)."""
    lo, hi = 0, a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@kernel()
def build(x: FloatArray, reach: float) -> Grid:
    """The cells of positions ``x`` ``(N, 2)``, each at least ``reach`` (plus 1%) wide."""
    n = x.shape[0]
    lo0, lo1, hi0, hi1 = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        if math.isfinite(x[i, 0]) and math.isfinite(x[i, 1]):
            lo0, hi0 = min(lo0, x[i, 0]), max(hi0, x[i, 0])
            lo1, hi1 = min(lo1, x[i, 1]), max(hi1, x[i, 1])
    cell = max(1.01 * reach * (1.0 + MARGIN), (hi0 - lo0) / _MAX_CELLS, (hi1 - lo1) / _MAX_CELLS)
    if not cell > 0.0:  # no reach and no extent (or no finite robot): one cell
        cell = 1.0
    one = not math.isfinite(cell)  # an extent beyond the floats: everyone in one cell
    nx, ny = 1, 1
    if hi0 >= lo0 and not one:
        nx = math.floor((hi0 - lo0) / cell) + 1
        ny = math.floor((hi1 - lo1) / cell) + 1
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        if not (math.isfinite(x[i, 0]) and math.isfinite(x[i, 1])):
            keys[i] = _OUTSIDE
        elif one:
            keys[i] = 0
        else:
            cx = min(math.floor((x[i, 0] - lo0) / cell), nx - 1)
            cy = min(math.floor((x[i, 1] - lo1) / cell), ny - 1)
            keys[i] = cx * ny + cy
    order = np.argsort(keys, kind="mergesort")
    return Grid(keys, order, keys[order], nx, ny, cell)


@kernel()
def _run(g: Grid, cx: int, cy0: int, cy1: int, buf: IntArray, count: int) -> int:
    """Append the robots of cells (cx, cy0 .. cy1) (clamped to the grid) to ``buf[count:]``."""
    if cx < 0 or cx >= g.nx:
        return count
    lo, hi = cx * g.ny + max(cy0, 0), cx * g.ny + min(cy1, g.ny - 1)
    s = _first_at_least(g.sorted_keys, lo)
    while s < g.sorted_keys.shape[0] and g.sorted_keys[s] <= hi:
        buf[count] = g.order[s]
        count += 1
        s += 1
    return count


@kernel()
def ring(g: Grid, i: int, r: int, buf: IntArray, count: int) -> int:
    """Append the robots of the cells at Chebyshev distance ``r`` from robot i's to ``buf[count:]``.

    After rings 0 .. r, every robot not yet seen is farther than about ``r * g.cell`` from
    robot i. Robot i itself is in ring 0; a robot in no cell sees nothing.
    """
    key = g.keys[i]
    if key == _OUTSIDE:
        return count
    cx, cy = key // g.ny, key % g.ny
    if r == 0:
        return _run(g, cx, cy, cy, buf, count)
    count = _run(g, cx - r, cy - r, cy + r, buf, count)
    for dx in range(-r + 1, r):
        if cy - r >= 0:
            count = _run(g, cx + dx, cy - r, cy - r, buf, count)
        if cy + r < g.ny:
            count = _run(g, cx + dx, cy + r, cy + r, buf, count)
    return _run(g, cx + r, cy - r, cy + r, buf, count)


@kernel()
def _sort_small(a: IntArray, lo: int, hi: int) -> None:
    """Sort ``a[lo:hi]`` ascending in place: by insertion for a few entries (a neighbour list;
    numba's ``sort`` of a slice costs about 2 us), else by ``sort``."""
    if hi - lo > 32:
        a[lo:hi].sort()
        return
    for p in range(lo + 1, hi):
        v, q = a[p], p - 1
        while q >= lo and a[q] > v:
            a[q + 1] = a[q]
            q -= 1
        a[q + 1] = v


@kernel()
def neighbourhood(x: FloatArray, reach: float) -> Near:
    """The cells of positions ``x`` ``(N, 2)`` for ``reach`` and every robot's neighbours within
    it (:func:`build`, :func:`within`)."""
    g = build(x, reach)
    start, nbr = within(g, x, reach)
    return Near(g, start, nbr, reach)


@kernel()
def neighbours(x: FloatArray, reach: float) -> tuple[IntArray, IntArray]:
    """Every robot's neighbours within a finite ``reach`` of positions ``x`` ``(N, 2)``, as CSR:
    :func:`within` of :func:`build`'s cells."""
    return within(build(x, reach), x, reach)


@kernel()
def within(g: Grid, x: FloatArray, reach: float) -> tuple[IntArray, IntArray]:
    """Every robot's neighbours within a finite ``reach`` of positions ``x`` ``(N, 2)``, as CSR,
    from cells ``g`` of ``x`` at least ``reach`` wide (:func:`build`).

    Returns ``start`` ``(N + 1,)`` and ``nbr``: robot i's neighbours are
    ``nbr[start[i]:start[i + 1]]``, in ascending order, every j != i with
    ``|x_i - x_j|^2 <= reach^2`` and possibly some up to a relative 1e-9 beyond. Small teams
    (up to :data:`DENSE_MAX` robots) are compared pair by pair, without the cells.
    """
    n = x.shape[0]
    reach2 = reach * reach * (1.0 + MARGIN)
    start = np.empty(n + 1, dtype=np.int64)
    start[0] = 0
    if n <= DENSE_MAX:
        nbr = np.empty(max(1, n * (n - 1)), dtype=np.int64)
        for i in range(n):
            top = start[i]
            for j in range(n):
                ex, ey = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
                if j != i and ex * ex + ey * ey <= reach2:
                    nbr[top] = j
                    top += 1
            start[i + 1] = top
        return start, nbr[: start[n]]
    span = reach * (1.0 + MARGIN) / g.cell  # cells a pair within reach can be apart
    w = max(1, math.ceil(span)) if span < g.nx + g.ny else g.nx + g.ny
    nbr = np.empty(8 * n, dtype=np.int64)
    cand = np.empty(n, dtype=np.int64)
    for i in range(n):
        count = 0
        key = g.keys[i]
        if key != _OUTSIDE:
            cx, cy = key // g.ny, key % g.ny
            for dx in range(-w, w + 1):
                count = _run(g, cx + dx, cy - w, cy + w, cand, count)
        top = start[i]
        if nbr.shape[0] < top + count:
            grown = np.empty(2 * (top + count), dtype=np.int64)
            grown[:top] = nbr[:top]
            nbr = grown
        for q in range(count):
            j = cand[q]
            ex, ey = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
            if j != i and ex * ex + ey * ey <= reach2:
                nbr[top] = j
                top += 1
        _sort_small(nbr, start[i], top)
        start[i + 1] = top
    return start, nbr[: start[n]]
