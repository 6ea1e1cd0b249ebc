"""The barrier-kind table (docs/model.md §2, §4-6, §9): one entry per kind of filter row.

An entry (a :class:`~typing.NamedTuple` class, see :mod:`.tables`) has ``code`` (its
:class:`~splitcbf_env.safety.problem.RowKind`, whose name and relaxation level infos, summaries
and docs read), two kernels, ``candidates`` (how many objects it may constrain robot i
against) and ``jet`` (the barrier's value and gradient at robot i's control point p for one of
them, see :func:`.tables.jet`), and ``most`` (plain Python: the most candidates any robot of a
world has, which sizes the row buffers, :func:`.filter.row_width`). :func:`robot_rows` writes,
per entry in table order, one row G u <= b for every candidate whose jet is ``ok``, as robot i's
model makes it (:func:`.models.row`): eq. 17's G = -dh/dp, b = share kappa(h) + dh/dt for single
integrators and unicycles, the high-order row of docs/model.md §9.8 for double integrators.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import literal_unroll

from ..core.compiled import kernel
from ..safety.problem import RowKind
from ..types import BoolArray, FloatArray, IntArray
from . import models, tables
from .grid import neighbours
from .layout import Consts, State
from .walls import Walls

__all__ = ["BARRIERS", "Context", "context", "deadline_value", "robot_rows"]

Jet = tuple[bool, float, float, float, float, float, float, float, float, int, int]
"""``(ok, h, dh/dp_x, dh/dp_y, dh/dt, d1, d2, share, weight, level, index)``, see
:func:`.tables.jet`."""

_NO_ROW: Jet = (False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0)


class Context(NamedTuple):
    """What every robot's rows of one copy read (:func:`context`)."""

    pending: BoolArray  # (M,) tasks neither satisfied nor missed
    p: FloatArray  # (N, 2) control points
    h_task: FloatArray  # (M, N) eq. 6's h at p
    unit: FloatArray  # (M, N, 2) the unit n from each task's centre to p
    obs: FloatArray  # (K, 2) the obstacles at t: o_k(t) = o_k + v_k t (docs/model.md §9.3)
    rank: IntArray  # (N, M) each robot's deadline ranks, by (-alpha, deadline), stable
    start: IntArray  # (N + 1,) CSR start of each robot's near robots
    near: IntArray  # the grid's neighbours within the sensing range plus the largest radius


@kernel(inline="always", error_model="numpy")
def deadline_value(
    c: Consts, m: int, i: int, t: float, px: float, py: float
) -> tuple[float, float, float]:
    """Eq. 6 for task m at robot i's point p (docs/model.md §2): ``(h, n_x, n_y)``, n the unit
    from the task's centre to p (0 at the centre). A unicycle's disc shrinks by its look-ahead
    l (docs/model.md §9.4)."""
    dx, dy = px - c.task_center[m, 0], py - c.task_center[m, 1]
    dist = np.sqrt(dx * dx + dy * dy)
    safe = dist if dist > 0.0 else 1.0
    h = (c.deadline[m] - t) - (dist - (c.task_radius[m] - c.lookahead[i])) / c.speed[i]
    return h, dx / safe, dy / safe


@kernel(error_model="numpy")
def _before(a: float, b: float) -> bool:
    """numpy's sort order of floats: a < b, NaN last."""
    return a < b or (np.isnan(b) and not np.isnan(a))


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


@kernel(inline="always", error_model="numpy")
def context(c: Consts, s: State, e: int) -> Context:
    """The :class:`Context` of copy ``e`` at state ``s``."""
    n, n_tasks, n_obs = c.radius.shape[0], c.deadline.shape[0], c.obstacle_radius.shape[0]
    t, alpha, x, heading = s.t[e], s.alpha[e], s.x[e], s.heading[e]
    pending = np.empty(n_tasks, dtype=np.bool_)
    for m in range(n_tasks):
        pending[m] = not (s.satisfied[e, m] or s.missed[e, m])
    p = np.empty((n, 2))
    h_task, unit = np.empty((n_tasks, n)), np.empty((n_tasks, n, 2))
    for i in range(n):
        p[i, 0], p[i, 1] = models.control_point(c, x, heading, i)
        for m in range(n_tasks):
            h_task[m, i], unit[m, i, 0], unit[m, i, 1] = deadline_value(
                c, m, i, t, p[i, 0], p[i, 1]
            )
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
    start, near = neighbours(x, c.sense + np.max(c.radius))
    return Context(pending, p, h_task, unit, obs, rank, start, near)


class Obstacles(NamedTuple):
    """Discs o_k(t) = o_k + v_k t, sensed from the centre: h = |p - o|^2 - (rho + l + r_k)^2,
    dh/dt = -dh/dp . v_k (docs/model.md §4, §9.3)."""

    code: int = int(RowKind.OBSTACLE)
    level: int = RowKind.OBSTACLE.level

    def candidates(kind, c: Consts, s: State, e: int, i: int, ctx: Context) -> int:
        """Every obstacle."""
        return c.obstacle_radius.shape[0]

    def most(kind, c: Consts) -> int:
        """Every obstacle."""
        return c.obstacle_radius.shape[0]

    def jet(kind, c: Consts, s: State, e: int, i: int, q: int, ctx: Context) -> Jet:
        """Obstacle q, if its surface is within the sensing range."""
        x, obs, p, r_k = s.x[e], ctx.obs, ctx.p, c.obstacle_radius[q]
        cx, cy = x[i, 0] - obs[q, 0], x[i, 1] - obs[q, 1]
        gap = np.sqrt(cx * cx + cy * cy) - (c.radius[i] + r_k)
        if not gap + c.radius[i] <= c.sense:
            return _NO_ROW
        dx, dy = p[i, 0] - obs[q, 0], p[i, 1] - obs[q, 1]
        gx, gy = 2.0 * dx, 2.0 * dy
        reach = c.reach[i] + r_k
        h = dx * dx + dy * dy - reach * reach
        h_t = -(gx * c.obstacle_velocity[q, 0] + gy * c.obstacle_velocity[q, 1])
        wx, wy = s.v[e, i, 0] - c.obstacle_velocity[q, 0], s.v[e, i, 1] - c.obstacle_velocity[q, 1]
        d1, d2 = gx * wx + gy * wy, 2.0 * (wx * wx + wy * wy)
        return True, h, gx, gy, h_t, d1, d2, 1.0, 1.0, kind.level, q


class Robots(NamedTuple):
    """Other robots j, sensed from the centre: h = |p_i - p_j|^2 - (rho_i + l_i + rho_j +
    l_j)^2, each robot taking half of kappa(h), in full against a failed robot (eq. 17,
    docs/model.md §4, §9.1); the robots beyond the sensing range have no row."""

    code: int = int(RowKind.ROBOT)
    level: int = RowKind.ROBOT.level

    def candidates(kind, c: Consts, s: State, e: int, i: int, ctx: Context) -> int:
        """The robots near i on the grid."""
        return ctx.start[i + 1] - ctx.start[i]

    def most(kind, c: Consts) -> int:
        """Every other robot."""
        return max(c.radius.shape[0] - 1, 0)

    def jet(kind, c: Consts, s: State, e: int, i: int, q: int, ctx: Context) -> Jet:
        """The q-th robot near i, if its surface is within the sensing range."""
        x, p, j = s.x[e], ctx.p, ctx.near[ctx.start[i] + q]
        cx, cy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        gap = np.sqrt(cx * cx + cy * cy) - (c.radius[i] + c.radius[j])
        if not gap + c.radius[i] <= c.sense:
            return _NO_ROW
        dx, dy = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
        reach = c.reach[i] + c.reach[j]
        h = dx * dx + dy * dy - reach * reach
        share = 1.0 if s.failed[e, j] else 0.5
        wx, wy = s.v[e, i, 0] - s.v[e, j, 0], s.v[e, i, 1] - s.v[e, j, 1]
        d1, d2 = 2.0 * (dx * wx + dy * wy), share * 2.0 * (wx * wx + wy * wy)
        return True, h, 2.0 * dx, 2.0 * dy, 0.0, d1, d2, share, 1.0, kind.level, j


class Connectivity(NamedTuple):
    """The connectivity disc: h_0 = (r_0 - l)^2 - |p - x_0|^2 (paper §II, docs/model.md §4)."""

    code: int = int(RowKind.CONNECTIVITY)
    level: int = RowKind.CONNECTIVITY.level

    def candidates(kind, c: Consts, s: State, e: int, i: int, ctx: Context) -> int:
        """One with a connectivity disc, else none."""
        return 1 if c.has_conn else 0

    def most(kind, c: Consts) -> int:
        """One with a connectivity disc, else none."""
        return int(c.has_conn)

    def jet(kind, c: Consts, s: State, e: int, i: int, q: int, ctx: Context) -> Jet:
        """The disc's barrier."""
        dx, dy = ctx.p[i, 0] - c.conn_center[0], ctx.p[i, 1] - c.conn_center[1]
        r0 = c.conn_radius - c.grow[i]
        h = r0 * r0 - (dx * dx + dy * dy)
        vx, vy = s.v[e, i, 0], s.v[e, i, 1]
        d1, d2 = -2.0 * (dx * vx + dy * vy), -2.0 * (vx * vx + vy * vy)
        return True, h, -2.0 * dx, -2.0 * dy, 0.0, d1, d2, 1.0, 1.0, kind.level, 0


class Inputs(NamedTuple):
    """The robot model's input rows (a unicycle's polygon, docs/model.md §9.4, a double
    integrator's speed row, §9.8; the model table's ``input_row``), never relaxed: not barriers,
    so no class-K or high-order term (share 0, dh/dt and d2 the bound)."""

    code: int = int(RowKind.INPUT)
    level: int = RowKind.INPUT.level

    def candidates(kind, c: Consts, s: State, e: int, i: int, ctx: Context) -> int:
        """The model's input rows."""
        return models.inputs(c, i)

    def most(kind, c: Consts) -> int:
        """The most input rows of the team's models."""
        return max((models.MODELS[code].inputs for code in set(c.model.tolist())), default=0)

    def jet(kind, c: Consts, s: State, e: int, i: int, q: int, ctx: Context) -> Jet:
        """Input row q as G u <= bound."""
        gx, gy, bound = models.input_row(c, s.heading[e], s.v[e], i, q)
        return True, 0.0, -gx, -gy, bound, 0.0, bound, 0.0, 1.0, kind.level, q


class Deadlines(NamedTuple):
    """Eq. 6 split by alpha: (alpha / v) n^T u <= kappa(alpha (h - eps - dt)) - alpha for every
    pending task with alpha > 0 (eq. 17, docs/model.md §2-§6), weighted 1 / alpha, at the
    deadline level plus the robot's rank of the task by share."""

    code: int = int(RowKind.DEADLINE)
    level: int = RowKind.DEADLINE.level

    def candidates(kind, c: Consts, s: State, e: int, i: int, ctx: Context) -> int:
        """Every task."""
        return c.deadline.shape[0]

    def most(kind, c: Consts) -> int:
        """Every task."""
        return c.deadline.shape[0]

    def jet(kind, c: Consts, s: State, e: int, i: int, q: int, ctx: Context) -> Jet:
        """Task q's split barrier alpha (h - eps - dt) (dh/dp = -n / v, dh/dt = -1), alpha held
        over the step; its Hessian in p is -alpha (I - n n^T) / (v |p - c_m|) (§9.8)."""
        a = s.alpha[e, q, i]
        if not (ctx.pending[q] and a > 0.0):
            return _NO_ROW
        nx, ny, speed = ctx.unit[q, i, 0], ctx.unit[q, i, 1], c.speed[i]
        gx, gy = -(a * nx / speed), -(a * ny / speed)
        h = a * (ctx.h_task[q, i] - c.margin - c.dt)
        level = kind.level + ctx.rank[i, q]
        vx, vy = s.v[e, i, 0], s.v[e, i, 1]
        along = nx * vx + ny * vy
        dx, dy = ctx.p[i, 0] - c.task_center[q, 0], ctx.p[i, 1] - c.task_center[q, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        across = vx * vx + vy * vy - along * along
        d2 = -(a * across / (speed * dist)) if dist > 0.0 else 0.0
        return True, h, gx, gy, -a, gx * vx + gy * vy - a, d2, 1.0, 1.0 / a, level, q


BARRIERS = (Obstacles(), Walls(), Robots(), Connectivity(), Inputs(), Deadlines())
"""The entries, in the order a robot's rows are written."""


@kernel(error_model="numpy", inline="always")
def robot_rows(
    c: Consts,
    s: State,
    e: int,
    i: int,
    ctx: Context,
    G: FloatArray,
    b: FloatArray,
    kind: IntArray,
    level: IntArray,
    index: IntArray,
    weight: FloatArray,
) -> int:
    """Write robot ``i``'s rows G u <= b (eq. 17) of copy ``e``, entry by entry of
    :data:`BARRIERS`; return how many. A failed robot has none (docs/model.md §9.1). Inlined
    into its caller: a call taking the named tuples would pay their reference counts for every
    robot."""
    if s.failed[e, i]:
        return 0
    count = 0
    for entry in literal_unroll(BARRIERS):
        for q in range(tables.candidates(entry, c, s, e, i, ctx)):
            ok, h, gx, gy, h_t, d1, d2, share, w, lvl, idx = tables.jet(entry, c, s, e, i, q, ctx)
            if ok:
                G[count, 0], G[count, 1], b[count] = models.row(c, i, h, gx, gy, h_t, d1, d2, share)
                weight[count] = w
                kind[count], index[count], level[count] = entry.code, idx, lvl
                count += 1
    return count
