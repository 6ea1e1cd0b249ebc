"""The reference velocity and the safety filter of one copy, compiled (paper eq. 13, 17, 19).

Rows are data: :func:`.barriers.robot_rows` is the one kernel that writes a robot's filter rows
G u <= b (eq. 17; normal, rhs, :class:`~splitcbf_env.safety.problem.RowKind`, relaxation level,
object index, weight; docs/model.md §4-6, §9) into buffers, from the barrier-kind and
robot-model tables. :func:`filter_copy` runs it for every
robot of copy ``e`` and then, per ``solver``, solves the rows with the one exact solver
(:func:`~splitcbf_env.safety.exact.solve_robot`, docs/model.md §6), only keeps them in
:class:`Rows` buffers (for the ``qpsolvers`` backend or a full filter result), or applies the
reference clipped to the speed disc (the ``off`` backend: no rows). The filter's reference of
a robot is its model's (:func:`.models.reference`): the reference velocity, or a double
integrator's tracking acceleration (docs/model.md §9.8), whose disc is then a_max.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.compiled import kernel
from ..safety.exact import candidates, solve_robot
from ..safety.problem import FilterProblem, FilterStatus, RowKind
from ..types import BoolArray, FloatArray
from . import barriers
from .barriers import context, robot_rows
from .layout import Consts, State, Step
from .models import reference as model_reference

__all__ = [
    "NO_SOLVE",
    "OFF",
    "ROWS",
    "SOLVE",
    "Rows",
    "as_problem",
    "filter_copy",
    "row_buffers",
]

_DEADLINE = int(RowKind.DEADLINE)
_INVALID, _OFF = int(FilterStatus.INVALID_INPUT), int(FilterStatus.OFF)

NO_SOLVE, SOLVE, ROWS, OFF = 0, 1, 2, 3
"""``solver`` codes of :func:`filter_copy`: nothing (the reference only), the exact solve, the
rows only (solved outside, e.g. by qpsolvers), the ``off`` backend."""


class Rows(NamedTuple):
    """Every robot's rows as data: B copies, N robots, R row slots (the first ``count`` used).

    ``slack`` and ``relaxed`` are each row's slack (speed units) and whether it was relaxed,
    written by the exact solve. A batch of 0 copies means: keep no rows.
    """

    G: np.ndarray  # (B, N, R, 2) row normals
    b: np.ndarray  # (B, N, R) right-hand sides
    kind: np.ndarray  # (B, N, R) int64 RowKind codes
    level: np.ndarray  # (B, N, R) int64 relaxation levels
    index: np.ndarray  # type: ignore[assignment]  # (B, N, R) obstacle, robot or task index
    weight: np.ndarray  # (B, N, R) relaxation weights
    slack: np.ndarray  # (B, N, R)
    relaxed: np.ndarray  # (B, N, R) bool
    count: np.ndarray  # type: ignore[assignment]  # (B, N) int64 rows used
    target: np.ndarray  # (B, N, 2) the filter's reference (its model's, 0 for a failed robot)


def row_width(c: Consts) -> int:
    """The most rows a robot can have: the sum of every barrier kind's ``most``."""
    return sum(entry.most(c) for entry in barriers.BARRIERS)


def row_buffers(c: Consts, batch: int) -> Rows:
    """Zeroed :class:`Rows` for ``batch`` copies (``batch`` 0: none kept)."""
    n, width = c.radius.shape[0], row_width(c)
    f8, i8 = np.float64, np.int64
    return Rows(
        G=np.zeros((batch, n, width, 2), f8),
        b=np.zeros((batch, n, width), f8),
        kind=np.zeros((batch, n, width), i8),
        level=np.zeros((batch, n, width), i8),
        index=np.zeros((batch, n, width), i8),
        weight=np.zeros((batch, n, width), f8),
        slack=np.zeros((batch, n, width), f8),
        relaxed=np.zeros((batch, n, width), np.bool_),
        count=np.zeros((batch, n), i8),
        target=np.zeros((batch, n, 2), f8),
    )


def as_problem(rows: Rows, disc: FloatArray) -> FilterProblem:
    """The kept rows and references as a :class:`~splitcbf_env.safety.problem.FilterProblem`
    over ``B * N`` robots with R = the largest row count."""
    batch, n = rows.count.shape
    width = int(np.max(rows.count, initial=0))

    def flat(a: np.ndarray) -> np.ndarray:
        return a[:, :, :width].reshape(batch * n, width, *a.shape[3:])

    return FilterProblem(
        u_ref=rows.target.reshape(-1, 2),
        v_max=np.broadcast_to(disc, (batch, n)).reshape(-1),
        G=flat(rows.G),
        b=flat(rows.b),
        valid=np.arange(width) < rows.count.reshape(-1, 1),
        kind=flat(rows.kind),
        index=flat(rows.index),
        weight=flat(rows.weight),
        level=flat(rows.level),
    )


@kernel(error_model="numpy")
def _reference(
    v_max: FloatArray,
    speed: FloatArray,
    velocity: bool,
    p1: float,
    p2: float,
    alpha: FloatArray,
    pending: BoolArray,
    unit: FloatArray,
    action: FloatArray,
    u_ref: FloatArray,
) -> None:
    """u_ref = v_max a, plus eq. 13's deadline term -p2 sum_m alpha n_m / (2 p1 v) unless in
    ``velocity`` mode (``envs/actions.py: reference``)."""
    for i in range(u_ref.shape[0]):
        for d in range(2):
            scaled = action[i, d] * v_max[i]
            if velocity:
                u_ref[i, d] = scaled
                continue
            pull = 0.0
            for m in range(pending.shape[0]):
                term = (alpha[m, i] if pending[m] else 0.0) * unit[m, i, d]
                pull = term if m == 0 else pull + term
            pull = pull / speed[i]
            u_ref[i, d] = scaled + -p2 * pull / (2.0 * p1)


@kernel(inline="always", error_model="numpy")
def filter_copy(
    c: Consts, s: State, e: int, out: Step, rows: Rows, reference: bool, solver: int
) -> None:
    """Reference (eq. 13) and filter (eq. 19) of copy ``e`` at the old state ``s``.

    With ``reference``, writes ``out.u_ref[e]`` from ``out.action[e]`` (the clipped actions; not
    zeroed for failed robots); else reads the caller's ``out.u_ref[e]``. A failed robot's
    reference counts as zero (docs/model.md §9.1). Then per ``solver``:

    - ``SOLVE``: every robot's rows (:func:`.barriers.robot_rows`) solved exactly; writes
      ``out.u_filter[e]`` (exactly zero for failed robots; NaN where the input is not finite),
      ``out.status[e]``, ``out.slack[e]`` (the largest row slack), ``out.relaxed[e]`` (relaxed
      row kinds) and ``out.deadline_relaxed[e]`` (tasks whose deadline row was relaxed);
    - ``ROWS``: the rows only;
    - ``OFF``: no rows; ``out.u_filter[e]`` is the reference clipped to the speed disc,
      status ``OFF`` (``INVALID_INPUT`` where it is not finite), no slack.

    When ``rows`` holds copies, each robot's rows (and their slacks after a solve) are kept
    there; its row width R bounds every robot's row count either way.
    """
    n = c.radius.shape[0]
    ctx = context(c, s, e)
    if reference:
        alpha = s.alpha[e]
        _reference(
            c.v_max,
            c.speed,
            c.velocity_mode,
            c.p1,
            c.p2,
            alpha,
            ctx.pending,
            ctx.unit,
            out.action[e],
            out.u_ref[e],
        )
    if solver == NO_SOLVE:
        return
    u_ref, failed, keep = out.u_ref[e], s.failed[e], rows.count.shape[0] > 0
    width = rows.b.shape[2]
    G, b, weight = np.empty((width, 2)), np.empty(width), np.empty(width)
    kind, level = np.empty(width, dtype=np.int64), np.empty(width, dtype=np.int64)
    index = np.empty(width, dtype=np.int64)
    slack, relaxed = np.empty(width), np.empty(width, dtype=np.bool_)
    normals, work = np.empty((width, 2)), np.empty((2, width))
    slots = np.empty((2, width), dtype=np.int64)
    cands = np.empty((1, 2))
    for i in range(n):
        ux, uy = (0.0, 0.0) if failed[i] else (u_ref[i, 0], u_ref[i, 1])
        ux, uy = model_reference(c, i, ux, uy, s.v[e, i, 0], s.v[e, i, 1])
        v = c.disc[i]
        out.relaxed[e, i, :] = False
        out.deadline_relaxed[e, i, :] = False
        if solver == OFF:  # u_ref * min(1, v / |u_ref|): clipped to the speed disc
            speed = np.sqrt(ux * ux + uy * uy)
            scale = min(1.0, v / (speed if speed > 0.0 else 1.0))
            finite = np.isfinite(ux) and np.isfinite(uy)
            out.u_filter[e, i, 0] = ux * scale if finite else np.nan
            out.u_filter[e, i, 1] = uy * scale if finite else np.nan
            out.status[e, i], out.slack[e, i] = _OFF if finite else _INVALID, 0.0
            continue
        count = robot_rows(c, s, e, i, ctx, G, b, kind, level, index, weight)
        if solver == SOLVE:
            cands = candidates(count, cands)
            u0, u1, status = solve_robot(
                ux, uy, v, G, b, level, weight, count, slack, relaxed, normals, work, slots, cands
            )
            largest = 0.0
            for r in range(count):
                largest = max(largest, slack[r])
                if relaxed[r]:
                    out.relaxed[e, i, kind[r]] = True
                    if kind[r] == _DEADLINE:
                        out.deadline_relaxed[e, i, index[r]] = True
            out.u_filter[e, i, 0] = 0.0 if failed[i] else u0
            out.u_filter[e, i, 1] = 0.0 if failed[i] else u1
            out.status[e, i], out.slack[e, i] = status, largest
        if keep:
            rows.count[e, i] = count
            rows.target[e, i, 0] = 0.0 if failed[i] else ux
            rows.target[e, i, 1] = 0.0 if failed[i] else uy
            for r in range(count):
                rows.G[e, i, r, 0], rows.G[e, i, r, 1], rows.b[e, i, r] = G[r, 0], G[r, 1], b[r]
                rows.kind[e, i, r], rows.level[e, i, r] = kind[r], level[r]
                rows.index[e, i, r], rows.weight[e, i, r] = index[r], weight[r]
                if solver == SOLVE:
                    rows.slack[e, i, r], rows.relaxed[e, i, r] = slack[r], relaxed[r]
