"""The reference velocity and the safety filter of one copy, compiled (paper eq. 13, 17, 19).

Rows are data: :func:`robot_rows` is the one kernel that writes a robot's filter rows G u <= b
(eq. 17; normal, rhs, :class:`~splitcbf_env.safety.problem.RowKind`, relaxation level, object
index, weight; docs/model.md §4-6, §9) into buffers. :func:`filter_copy` runs it for every
robot of copy ``e`` and then, per ``solver``, solves the rows with the one exact solver
(:func:`~splitcbf_env.safety.exact.solve_robot`, docs/model.md §6), only keeps them in
:class:`Rows` buffers (for the ``qpsolvers`` backend or a full filter result), or applies the
reference clipped to the speed disc (the ``off`` backend: no rows).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.classk import kappa as class_k
from ..core.compiled import kernel
from ..safety.exact import candidates, solve_robot
from ..safety.problem import FilterProblem, FilterStatus, RowKind
from ..types import BoolArray, FloatArray, IntArray
from .grid import neighbours
from .layout import Consts, State, Step
from .walls import wall_count, wall_jet

__all__ = [
    "NO_SOLVE",
    "OFF",
    "ROWS",
    "SOLVE",
    "Rows",
    "as_problem",
    "filter_copy",
    "robot_rows",
    "row_buffers",
]

_kappa = kernel(error_model="numpy")(class_k)  # the class-K function (core/classk.py)

_OBSTACLE, _ROBOT = int(RowKind.OBSTACLE), int(RowKind.ROBOT)
_CONNECTIVITY, _DEADLINE, _INPUT = (
    int(RowKind.CONNECTIVITY),
    int(RowKind.DEADLINE),
    int(RowKind.INPUT),
)
_LEVEL_OBSTACLE, _LEVEL_ROBOT = RowKind.OBSTACLE.level, RowKind.ROBOT.level
_LEVEL_CONNECTIVITY, _LEVEL_DEADLINE = RowKind.CONNECTIVITY.level, RowKind.DEADLINE.level
_LEVEL_INPUT = RowKind.INPUT.level
_WALL = int(RowKind.WALL)


class Context(NamedTuple):
    """What every robot's rows of a copy read (:func:`_context`)."""

    pending: BoolArray
    p: FloatArray
    h_task: FloatArray
    unit: FloatArray
    obs: FloatArray
    rank: IntArray
    start: IntArray
    near: IntArray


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


def row_width(c: Consts) -> int:
    """The most rows a robot can have: obstacles, walls, other robots, connectivity, input,
    tasks."""
    n = c.radius.shape[0]
    return (
        c.obstacle_radius.shape[0]
        + c.wall_start.shape[0]
        + max(n - 1, 0)
        + int(c.has_conn)
        + 6 * int(c.any_unicycle)
        + c.deadline.shape[0]
    )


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
    )


def as_problem(rows: Rows, u_ref: FloatArray, failed: BoolArray, disc: FloatArray) -> FilterProblem:
    """The kept rows as a :class:`~splitcbf_env.safety.problem.FilterProblem` over ``B * N``
    robots with R = the largest row count (a failed robot's reference counts as zero)."""
    batch, n = rows.count.shape
    width = int(np.max(rows.count, initial=0))

    def flat(a: np.ndarray) -> np.ndarray:
        return a[:, :, :width].reshape(batch * n, width, *a.shape[3:])

    return FilterProblem(
        u_ref=np.where(failed[..., None], 0.0, u_ref).reshape(-1, 2),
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
def _before(a: float, b: float) -> bool:
    """numpy's sort order of floats: a < b, NaN last."""
    return a < b or (math.isnan(b) and not math.isnan(a))


@kernel(error_model="numpy")
def _ranks(key: FloatArray, order: IntArray, rank: IntArray) -> None:
    """``rank`` of each entry of ``key`` in its stable ascending order (ties by index)."""
    for m in range(key.shape[0]):
        q = m
        while q > 0 and _before(key[m], key[order[q - 1]]):
            order[q] = order[q - 1]
            q -= 1
        order[q] = m
    for q in range(key.shape[0]):
        rank[order[q]] = q


@kernel(error_model="numpy")
def _control_points(
    x: FloatArray, heading: FloatArray, lookahead: FloatArray, unicycles: bool, p: FloatArray
) -> None:
    """p = x + l e(theta) (docs/model.md §9.4); p = x without unicycles."""
    for i in range(x.shape[0]):
        if unicycles:
            p[i, 0] = x[i, 0] + lookahead[i] * math.cos(heading[i])
            p[i, 1] = x[i, 1] + lookahead[i] * math.sin(heading[i])
        else:
            p[i, 0], p[i, 1] = x[i, 0], x[i, 1]


@kernel(error_model="numpy")
def _deadline(
    center: FloatArray,
    radius: FloatArray,
    deadline: FloatArray,
    lookahead: FloatArray,
    speed: FloatArray,
    t: float,
    p: FloatArray,
    h: FloatArray,
    unit: FloatArray,
) -> None:
    """Eq. 6 at the filtered points (docs/model.md §2): h ``(M, N)`` and the unit n ``(M, N, 2)``.

    A unicycle's task disc shrinks by its look-ahead l (docs/model.md §9.4).
    """
    for m in range(deadline.shape[0]):
        for i in range(p.shape[0]):
            dx, dy = p[i, 0] - center[m, 0], p[i, 1] - center[m, 1]
            dist = np.sqrt(dx * dx + dy * dy)
            safe = dist if dist > 0.0 else 1.0
            unit[m, i, 0], unit[m, i, 1] = dx / safe, dy / safe
            h[m, i] = (deadline[m] - t) - (dist - (radius[m] - lookahead[i])) / speed[i]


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


@kernel(error_model="numpy")
def _context(
    c: Consts, s: State, e: int
) -> tuple[BoolArray, FloatArray, FloatArray, FloatArray, FloatArray, IntArray, IntArray, IntArray]:
    """What every robot's rows of copy ``e`` read: pending tasks ``(M,)``, control points
    ``(N, 2)``, eq. 6's h ``(M, N)`` and unit n ``(M, N, 2)``, the obstacles at t ``(K, 2)``
    (o_k(t) = o_k + v_k t, docs/model.md §9.3), each robot's deadline ranks ``(N, M)``
    (by (-alpha, deadline), stable) and the robots near each (CSR ``start`` ``(N + 1,)`` and
    ``near``: the grid's neighbours within the sensing range plus the largest radius, in
    ascending order, :func:`.grid.neighbours`)."""
    n, n_tasks, n_obs = c.radius.shape[0], c.deadline.shape[0], c.obstacle_radius.shape[0]
    t, alpha = s.t[e], s.alpha[e]
    pending = np.empty(n_tasks, dtype=np.bool_)
    for m in range(n_tasks):
        pending[m] = not (s.satisfied[e, m] or s.missed[e, m])
    p = np.empty((n, 2))
    h_task, unit = np.empty((n_tasks, n)), np.empty((n_tasks, n, 2))
    _control_points(s.x[e], s.heading[e], c.lookahead, c.any_unicycle, p)
    _deadline(c.task_center, c.task_radius, c.deadline, c.lookahead, c.speed, t, p, h_task, unit)
    obs = np.empty((n_obs, 2))
    for k in range(n_obs):
        obs[k, 0] = c.obstacle_center[k, 0] + c.obstacle_velocity[k, 0] * t
        obs[k, 1] = c.obstacle_center[k, 1] + c.obstacle_velocity[k, 1] * t
    key, order = np.empty(n_tasks), np.empty(n_tasks, dtype=np.int64)
    rank = np.empty((n, n_tasks), dtype=np.int64)
    for i in range(n):
        for m in range(n_tasks):
            key[m] = -alpha[m, i] + c.deadline_key[m]
        _ranks(key, order, rank[i])
    start, near = neighbours(s.x[e], c.sense + np.max(c.radius))
    return pending, p, h_task, unit, obs, rank, start, near


@kernel(error_model="numpy", inline="always")
def robot_rows(
    c: Consts,
    s: State,
    e: int,
    i: int,
    pending: BoolArray,
    p: FloatArray,
    h_task: FloatArray,
    unit: FloatArray,
    obs: FloatArray,
    rank: IntArray,
    start: IntArray,
    near: IntArray,
    G: FloatArray,
    b: FloatArray,
    kind: IntArray,
    level: IntArray,
    index: IntArray,
    weight: FloatArray,
) -> int:
    """Write robot ``i``'s rows G u <= b (eq. 17) of copy ``e``; return how many.

    In this order (docs/model.md §4, §9): sensed obstacles, sensed walls, sensed robots,
    connectivity, the unicycle input polygon, pending deadlines with alpha > 0. A failed robot
    has none (§9.1). The context comes from :func:`_context`. Inlined into its caller: a call
    taking the named tuples would pay their reference counts for every robot.
    """
    if s.failed[e, i]:
        return 0
    n_tasks, n_obs = c.deadline.shape[0], c.obstacle_radius.shape[0]
    x, heading, alpha, failed = s.x[e], s.heading[e], s.alpha[e], s.failed[e]
    code, gain, sense = c.class_k, c.gain, c.sense
    count = 0
    rad_i, reach_i = c.radius[i], c.radius[i] + c.lookahead[i]
    for k in range(n_obs):  # sensed from the centre; h = |p - o|^2 - (rho + l + r_k)^2
        cx, cy = x[i, 0] - obs[k, 0], x[i, 1] - obs[k, 1]
        gap = np.sqrt(cx * cx + cy * cy) - (rad_i + c.obstacle_radius[k])
        if not gap + rad_i <= sense:
            continue
        dx, dy = p[i, 0] - obs[k, 0], p[i, 1] - obs[k, 1]
        gx, gy = 2.0 * dx, 2.0 * dy
        reach = reach_i + c.obstacle_radius[k]
        h = dx * dx + dy * dy - reach * reach
        h_t = -(gx * c.obstacle_velocity[k, 0] + gy * c.obstacle_velocity[k, 1])
        G[count, 0], G[count, 1] = -gx, -gy
        b[count], weight[count] = _kappa(code, gain, h) + h_t, 1.0
        kind[count], index[count], level[count] = _OBSTACLE, k, _LEVEL_OBSTACLE
        count += 1
    # walls (fused/walls.py), until the barrier-kind table: the row of each jet
    ctx = Context(pending, p, h_task, unit, obs, rank, start, near)
    for q in range(wall_count(c, s, e, i, ctx)):
        ok, h, h_px, h_py, h_t, share, w, lv, idx = wall_jet(c, s, e, i, q, ctx)
        if not ok:
            continue
        G[count, 0], G[count, 1] = -h_px, -h_py
        b[count], weight[count] = share * _kappa(code, gain, h) + h_t, w
        kind[count], index[count], level[count] = _WALL, idx, lv
        count += 1
    for q in range(start[i], start[i + 1]):  # kappa(h) / 2, in full against a failed robot
        j = near[q]  # (§9.1); the robots beyond the sensing range have no row
        cx, cy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        gap = np.sqrt(cx * cx + cy * cy) - (rad_i + c.radius[j])
        if not gap + rad_i <= sense:
            continue
        dx, dy = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
        reach = reach_i + (c.radius[j] + c.lookahead[j])
        h = dx * dx + dy * dy - reach * reach
        G[count, 0], G[count, 1] = -(2.0 * dx), -(2.0 * dy)
        share = 1.0 if failed[j] else 0.5
        b[count], weight[count] = _kappa(code, gain, h) * share, 1.0
        kind[count], index[count], level[count] = _ROBOT, j, _LEVEL_ROBOT
        count += 1
    if c.has_conn:  # h_0 = (r_0 - l)^2 - |p - x_0|^2
        dx, dy = p[i, 0] - c.conn_center[0], p[i, 1] - c.conn_center[1]
        r0 = c.conn_radius - c.lookahead[i]
        G[count, 0], G[count, 1] = -(-2.0 * dx), -(-2.0 * dy)
        b[count] = _kappa(code, gain, r0 * r0 - (dx * dx + dy * dy))
        weight[count] = 1.0
        kind[count], index[count], level[count] = _CONNECTIVITY, 0, _LEVEL_CONNECTIVITY
        count += 1
    if c.unicycle[i]:  # core/unicycle.py: input_rows, body normals turned by theta
        cos, sin = math.cos(heading[i]), math.sin(heading[i])
        half = c.turn_half[i]
        for r in range(6):
            bx = (1.0, 1.0, -1.0, -1.0, 0.0, 0.0)[r]
            by = (half, -half, half, -half, 1.0, -1.0)[r]
            G[count, 0], G[count, 1] = cos * bx - sin * by, sin * bx + cos * by
            b[count] = c.v_max[i] if r < 4 else c.turn_ymax[i]
            weight[count] = 1.0
            kind[count], index[count], level[count] = _INPUT, r, _LEVEL_INPUT
            count += 1
    for m in range(n_tasks):  # (alpha / v) n^T u <= kappa(alpha (h - eps - dt)) - alpha
        a = alpha[m, i]
        if not (pending[m] and a > 0.0):
            continue
        G[count, 0] = a * unit[m, i, 0] / c.speed[i]
        G[count, 1] = a * unit[m, i, 1] / c.speed[i]
        b[count] = _kappa(code, gain, a * (h_task[m, i] - c.margin - c.dt)) - a
        weight[count] = 1.0 / a
        kind[count], index[count] = _DEADLINE, m
        level[count] = _LEVEL_DEADLINE + rank[i, m]
        count += 1
    return count


@kernel(error_model="numpy")
def filter_copy(
    c: Consts, s: State, e: int, out: Step, rows: Rows, reference: bool, solver: int
) -> None:
    """Reference (eq. 13) and filter (eq. 19) of copy ``e`` at the old state ``s``.

    With ``reference``, writes ``out.u_ref[e]`` from ``out.action[e]`` (the clipped actions; not
    zeroed for failed robots); else reads the caller's ``out.u_ref[e]``. A failed robot's
    reference counts as zero (docs/model.md §9.1). Then per ``solver``:

    - ``SOLVE``: every robot's rows (:func:`robot_rows`) solved exactly; writes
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
    pending, p, h_task, unit, obs, rank, start, near = _context(c, s, e)
    if reference:
        alpha = s.alpha[e]
        _reference(
            c.v_max,
            c.speed,
            c.velocity_mode,
            c.p1,
            c.p2,
            alpha,
            pending,
            unit,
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
        count = robot_rows(
            c,
            s,
            e,
            i,
            pending,
            p,
            h_task,
            unit,
            obs,
            rank,
            start,
            near,
            G,
            b,
            kind,
            level,
            index,
            weight,
        )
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
            for r in range(count):
                rows.G[e, i, r, 0], rows.G[e, i, r, 1], rows.b[e, i, r] = G[r, 0], G[r, 1], b[r]
                rows.kind[e, i, r], rows.level[e, i, r] = kind[r], level[r]
                rows.index[e, i, r], rows.weight[e, i, r] = index[r], weight[r]
                if solver == SOLVE:
                    rows.slack[e, i, r], rows.relaxed[e, i, r] = slack[r], relaxed[r]
