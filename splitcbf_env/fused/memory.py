"""The team's coverage memory, compiled (docs/model.md §9.5).

Every robot keeps a coverage grid (the cells of :func:`~splitcbf_env.core.search.cell_centers`):
a cell is marked once a sensing disc covers its centre. At each step (and at a reset) robot i
marks the cells its own disc covers at its new centre, then merges the grids of the robots it
hears at that step: without ``[communication]`` every robot hears every teammate (one team
grid), with it only its links of the step (``fused/advance.py: _links``), so news travel one
hop a step. Failed robots keep sensing and talking, as they keep detecting.

- :func:`mark_copy`: ``new.covered[e]`` from ``s.covered[e]`` at the new centres;
- :func:`mark_start`: the grids of a fresh state, in place;
- :func:`reward_coverage_copy`: the coverage term of ``out.reward[e]``
  (:class:`~splitcbf_env.core.rewards.RewardConfig` ``coverage``): the cells newly covered,
  the grids before the step against the discs at the new centres;
- :func:`memory_observe_copy`: the uncovered-cell slots of ``out.obs[e]`` (the last
  ``3 * memory_slots`` columns): each robot's nearest unmarked cell centres of its own grid,
  relative to it over L, with a present flag, padded with zeros;
"""

from __future__ import annotations

import numpy as np

from ..core.compiled import kernel
from ..types import BoolArray, FloatArray
from .advance import _links
from .grid import _first_at_least
from .layout import Consts, State, Step
from .observe import _DIST, _UNCOVERED, _W_UNCOVERED, _nearest

__all__ = ["mark_copy", "mark_start", "memory_observe_copy", "reward_coverage_copy"]


@kernel(inline="always", error_model="numpy")
def _in_disc(cells: FloatArray, q: int, x0: float, x1: float, reach: float) -> bool:
    """A sensing disc at (x0, x1) (``reach``: its range squared) covers cell q's centre."""
    d0, d1 = cells[q, 0] - x0, cells[q, 1] - x1
    return d0 * d0 + d1 * d1 <= reach


@kernel(error_model="numpy")
def _mark(cells: FloatArray, nx: int, x0: float, x1: float, sense: float, grid: BoolArray) -> None:
    """Set ``grid[q]`` for every cell whose centre lies within ``sense`` of (x0, x1).

    ``cells`` are the grid's centres row by row (``nx`` per row, :func:`~splitcbf_env.core.
    search.cell_centers`); only the rows and columns within reach (and one more each side) are
    tested, each with the test of every cell: |c_q - x|^2 <= sense^2.
    """
    if not (np.isfinite(x0) and np.isfinite(x1)):
        return  # no cell is within a finite distance
    columns, rows = cells[:nx, 0], cells[::nx, 1]
    c0 = max(_first_at_least(columns, x0 - sense) - 1, 0)
    c1 = min(_first_at_least(columns, x0 + sense) + 1, nx)
    r0 = max(_first_at_least(rows, x1 - sense) - 1, 0)
    r1 = min(_first_at_least(rows, x1 + sense) + 1, rows.shape[0])
    reach = sense * sense
    for row in range(r0, r1):
        for col in range(c0, c1):
            q = row * nx + col
            if _in_disc(cells, q, x0, x1, reach):
                grid[q] = True


@kernel(inline="always", error_model="numpy")
def _share(c: Consts, x: FloatArray, seed: int, k: int, old: BoolArray, new: BoolArray) -> None:
    """``new[i]`` = robot i's grid ``old[i]`` plus its disc at ``x[i]``, merged with the same of
    every robot it hears at step k (``new`` may be ``old``).

    Row by row (each robot's grid is contiguous); a disc marks only the cells near it.
    """
    cells = c.cell_center
    n, g = x.shape[0], cells.shape[0]
    if g == 0:
        return
    nx = 1
    while nx < g and cells[nx, 1] == cells[0, 1]:
        nx += 1
    if not c.has_comm:  # one team grid
        hit = np.zeros(g, np.bool_)
        for i in range(n):
            for q in range(g):
                hit[q] = hit[q] or old[i, q]
        for i in range(n):
            _mark(cells, nx, x[i, 0], x[i, 1], c.sense, hit)
        for i in range(n):
            new[i, :] = hit
        return
    own = old.copy()
    for i in range(n):
        _mark(cells, nx, x[i, 0], x[i, 1], c.sense, own[i])
    start, nbr = _links(x, seed, k, c.comm_range, c.dropout)  # CSR, as the splitting update
    for i in range(n):
        row = new[i]
        row[:] = own[i]
        for p in range(start[i], start[i + 1]):
            heard = own[nbr[p]]
            for q in range(g):
                row[q] = row[q] or heard[q]


@kernel(inline="always", error_model="numpy")
def mark_copy(c: Consts, s: State, e: int, new: State) -> None:
    """Copy e's grids after the step (module docstring); reads ``new.x``, ``k`` and ``link_seed``."""
    _share(c, new.x[e], new.link_seed[e], new.k[e], s.covered[e], new.covered[e])


@kernel(error_model="numpy")
def mark_start(c: Consts, s: State) -> None:
    """Every copy's grids at its state (a reset's: the grids are empty), in place."""
    for e in range(s.x.shape[0]):
        _share(c, s.x[e], s.link_seed[e], s.k[e], s.covered[e], s.covered[e])


@kernel(inline="always", error_model="numpy")
def reward_coverage_copy(c: Consts, s: State, e: int, new: State, out: Step) -> None:
    """Add ``c.r_coverage`` x the cells newly covered by the step from ``s`` to ``new`` to
    ``out.reward[e]`` (nothing with a zero weight).

    Team (``c.r_team``): the cells some disc covers at ``new.x`` that no robot's grid held in
    ``s`` (the union of the grids: every cell a disc covered since the reset, whatever was
    shared), the same count for every robot. Per robot: the cells robot i's own disc covers that
    its own grid in ``s`` did not hold (under ``[communication]`` a cell it heard of earns it
    nothing; two robots entering one cell at one step are both paid).
    """
    w = c.r_coverage
    if w == 0.0:
        return
    cells, old, x, reward = c.cell_center, s.covered[e], new.x[e], out.reward[e]
    n, g = x.shape[0], cells.shape[0]
    reach = c.sense * c.sense
    if c.r_team:
        fresh = 0
        for q in range(g):
            seen, hit = False, False
            for i in range(n):
                seen = seen or old[i, q]
                hit = hit or _in_disc(cells, q, x[i, 0], x[i, 1], reach)
            fresh += hit and not seen
        for i in range(n):
            reward[i] += w * fresh
        return
    for i in range(n):
        fresh = 0
        for q in range(g):
            fresh += not old[i, q] and _in_disc(cells, q, x[i, 0], x[i, 1], reach)
        reward[i] += w * fresh


@kernel(inline="always", error_model="numpy")
def memory_observe_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """The uncovered-cell slots of ``out.obs[e]`` at state ``s`` (none without memory slots)."""
    slots = c.memory_slots
    if slots == 0:
        return
    cells, scale, x, covered, obs = c.cell_center, c.frame_scale, s.x[e], s.covered[e], out.obs[e]
    g = cells.shape[0]
    rows = np.empty((g, 4))
    best = np.empty((slots, 2))
    for i in range(x.shape[0]):
        for q in range(g):
            rows[q, 0] = (cells[q, 0] - x[i, 0]) / scale
            rows[q, 1] = (cells[q, 1] - x[i, 1]) / scale
            d2 = rows[q, 0] * rows[q, 0] + rows[q, 1] * rows[q, 1]
            rows[q, _DIST] = np.inf if covered[i, q] else d2
        _nearest(rows, g, _W_UNCOVERED - 1, slots, obs, i, c.obs_start[_UNCOVERED], best)
