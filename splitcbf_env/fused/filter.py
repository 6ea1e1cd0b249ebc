"""The reference velocity and the safety filter of one copy, compiled (paper eq. 13, 17, 19).

:func:`filter_copy` computes, for copy ``e`` of a batch, what the numpy path computes with
``envs/actions.py: reference`` and ``engine.filter_velocities`` with the exact backend: the
reference velocities, each robot's filter rows in the order ``safety/assemble.py: assemble``
makes them (docs/model.md §4-5, §9) and their exact solution with the lexicographic relaxation
of ``safety/exact.py: solve_exact`` (docs/model.md §6). A robot's rows depend on that robot
only, so solving robot by robot reproduces the batched solve; the candidate projection is the
same compiled ``_project_one``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..safety.exact import _BISECTIONS, FEAS_TOL, _project_one
from ..safety.problem import FilterStatus, RowKind
from ..types import BoolArray, FloatArray, IntArray
from .layout import Consts, State, Step

__all__ = ["filter_copy"]

_OBSTACLE, _ROBOT = int(RowKind.OBSTACLE), int(RowKind.ROBOT)
_CONNECTIVITY, _DEADLINE, _INPUT = (
    int(RowKind.CONNECTIVITY),
    int(RowKind.DEADLINE),
    int(RowKind.INPUT),
)
_LEVEL_OBSTACLE, _LEVEL_ROBOT = RowKind.OBSTACLE.level, RowKind.ROBOT.level
_LEVEL_CONNECTIVITY, _LEVEL_DEADLINE = RowKind.CONNECTIVITY.level, RowKind.DEADLINE.level
_LEVEL_INPUT = RowKind.INPUT.level
_OK, _RELAXED = int(FilterStatus.OK), int(FilterStatus.RELAXED)
_FALLBACK, _INVALID = int(FilterStatus.FALLBACK), int(FilterStatus.INVALID_INPUT)


@njit(cache=True, nogil=True)
def _kappa(code: int, gain: float, r: float) -> float:
    """Extended class-K function (docs/model.md §3): g r, g r|r| or g r^3 (``layout.CLASS_K``)."""
    if code == 0:
        return gain * r
    if code == 1:
        return gain * r * abs(r)
    return gain * math.pow(r, 3.0)


@njit(cache=True, nogil=True)
def _before(a: float, b: float) -> bool:
    """numpy's sort order of floats: a < b, NaN last."""
    return a < b or (b != b and a == a)


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _control_points(c: Consts, s: State, e: int, p: FloatArray) -> None:
    """p = x + l e(theta) (docs/model.md §9.4); p = x without unicycles."""
    x = s.x[e]
    for i in range(x.shape[0]):
        if c.any_unicycle:
            look = c.lookahead[i]
            p[i, 0] = x[i, 0] + look * math.cos(s.heading[e, i])
            p[i, 1] = x[i, 1] + look * math.sin(s.heading[e, i])
        else:
            p[i, 0], p[i, 1] = x[i, 0], x[i, 1]


@njit(cache=True, nogil=True)
def _deadline(c: Consts, t: float, p: FloatArray, h: FloatArray, unit: FloatArray) -> None:
    """Eq. 6 at the filtered points (docs/model.md §2): h ``(M, N)`` and the unit n ``(M, N, 2)``."""
    for m in range(c.deadline.shape[0]):
        for i in range(p.shape[0]):
            dx, dy = p[i, 0] - c.task_center[m, 0], p[i, 1] - c.task_center[m, 1]
            dist = np.sqrt(dx * dx + dy * dy)
            safe = dist if dist > 0.0 else 1.0
            unit[m, i, 0], unit[m, i, 1] = dx / safe, dy / safe
            reach = c.task_radius[m] - c.lookahead[i]
            h[m, i] = (c.deadline[m] - t) - (dist - reach) / c.speed[i]


@njit(cache=True, nogil=True)
def _reference(
    c: Consts, s: State, e: int, unit: FloatArray, action: FloatArray, u_ref: FloatArray
) -> None:
    """u_ref = v_max a, plus eq. 13's deadline term -p2 sum_m alpha n_m / (2 p1 v) in coverage mode."""
    for i in range(u_ref.shape[0]):
        for d in range(2):
            scaled = action[i, d] * c.v_max[i]
            if c.velocity_mode:
                u_ref[i, d] = scaled
                continue
            pull = 0.0
            for m in range(c.deadline.shape[0]):
                pending = not (s.satisfied[e, m] or s.missed[e, m])
                term = (s.alpha[e, m, i] if pending else 0.0) * unit[m, i, d]
                pull = term if m == 0 else pull + term
            pull = pull / c.speed[i]
            u_ref[i, d] = scaled + -c.p2 * pull / (2.0 * c.p1)


@njit(cache=True, nogil=True)
def _assemble_robot(
    c: Consts,
    s: State,
    e: int,
    i: int,
    p: FloatArray,
    h_task: FloatArray,
    unit: FloatArray,
    rank: IntArray,
    G: FloatArray,
    b: FloatArray,
    kind: IntArray,
    index: IntArray,
    weight: FloatArray,
    level: IntArray,
) -> int:
    """Robot i's valid rows G u <= b (eq. 17, docs/model.md §4, §9), in ``assemble``'s order.

    Obstacles, robots, connectivity, input polygon, deadlines; returns the number of rows.
    """
    x, t, code, gain = s.x[e], s.t[e], c.class_k, c.gain
    sense, rad_i = c.sense, c.radius[i]
    reach_i = c.radius[i] + c.lookahead[i]
    count = 0
    for k in range(c.obstacle_radius.shape[0]):
        ox = c.obstacle_center[k, 0] + c.obstacle_velocity[k, 0] * t
        oy = c.obstacle_center[k, 1] + c.obstacle_velocity[k, 1] * t
        cx, cy = x[i, 0] - ox, x[i, 1] - oy
        gap = np.sqrt(cx * cx + cy * cy) - (rad_i + c.obstacle_radius[k])
        if not gap + rad_i <= sense:
            continue
        dx, dy = p[i, 0] - ox, p[i, 1] - oy
        gx, gy = 2.0 * dx, 2.0 * dy
        reach = reach_i + c.obstacle_radius[k]
        h = dx * dx + dy * dy - reach * reach
        h_t = -(gx * c.obstacle_velocity[k, 0] + gy * c.obstacle_velocity[k, 1])
        G[count, 0], G[count, 1] = -gx, -gy
        b[count] = _kappa(code, gain, h) + h_t
        kind[count], index[count], weight[count] = _OBSTACLE, k, 1.0
        level[count] = _LEVEL_OBSTACLE
        count += 1
    for j in range(x.shape[0]):
        if j == i:
            continue
        cx, cy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
        gap = np.sqrt(cx * cx + cy * cy) - (rad_i + c.radius[j])
        if not gap + rad_i <= sense:
            continue
        dx, dy = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
        reach = reach_i + (c.radius[j] + c.lookahead[j])
        h = dx * dx + dy * dy - reach * reach
        G[count, 0], G[count, 1] = -(2.0 * dx), -(2.0 * dy)
        b[count] = _kappa(code, gain, h) * (1.0 if s.failed[e, j] else 0.5)
        kind[count], index[count], weight[count] = _ROBOT, j, 1.0
        level[count] = _LEVEL_ROBOT
        count += 1
    if c.has_conn:
        dx, dy = p[i, 0] - c.conn_center[0], p[i, 1] - c.conn_center[1]
        r0 = c.conn_radius - c.lookahead[i]
        G[count, 0], G[count, 1] = -(-2.0 * dx), -(-2.0 * dy)
        b[count] = _kappa(code, gain, r0 * r0 - (dx * dx + dy * dy))
        kind[count], index[count], weight[count] = _CONNECTIVITY, 0, 1.0
        level[count] = _LEVEL_CONNECTIVITY
        count += 1
    if c.unicycle[i]:
        # core/unicycle.py: input_rows, the body-frame normals rotated by the heading
        cos, sin = math.cos(s.heading[e, i]), math.sin(s.heading[e, i])
        half = c.turn_half[i]
        for r in range(6):
            bx = (1.0, 1.0, -1.0, -1.0, 0.0, 0.0)[r]
            by = (half, -half, half, -half, 1.0, -1.0)[r]
            G[count, 0], G[count, 1] = cos * bx - sin * by, sin * bx + cos * by
            b[count] = c.v_max[i] if r < 4 else c.turn_ymax[i]
            kind[count], index[count], weight[count] = _INPUT, r, 1.0
            level[count] = _LEVEL_INPUT
            count += 1
    for m in range(c.deadline.shape[0]):
        alpha = s.alpha[e, m, i]
        if s.satisfied[e, m] or s.missed[e, m] or not alpha > 0.0:
            continue
        G[count, 0] = alpha * unit[m, i, 0] / c.speed[i]
        G[count, 1] = alpha * unit[m, i, 1] / c.speed[i]
        b[count] = _kappa(code, gain, alpha * (h_task[m, i] - c.margin - c.dt)) - alpha
        kind[count], index[count], weight[count] = _DEADLINE, m, 1.0 / alpha
        level[count] = _LEVEL_DEADLINE + rank[m]
        count += 1
    return count


@njit(cache=True, nogil=True)
def _min_level_slack(
    g: FloatArray, b: FloatArray, shift: FloatArray, v: float, hi: float, cands: FloatArray
) -> float:
    """Smallest s in [0, hi] with {g u <= b + s shift} ∩ disc non-empty (bisection, §6)."""
    if _project_one(0.0, 0.0, g, b, v, cands)[2]:
        return 0.0
    lo = 0.0
    trial = np.empty_like(b)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        for r in range(b.shape[0]):
            trial[r] = b[r] + mid * shift[r]
        if _project_one(0.0, 0.0, g, trial, v, cands)[2]:
            hi = mid
        else:
            lo = mid
    return hi


@njit(cache=True, nogil=True)
def _relax(
    g: FloatArray, b: FloatArray, level: IntArray, weight: FloatArray, v: float, cands: FloatArray
) -> FloatArray:
    """Lexicographic minimal-slack rhs of the live rows (docs/model.md §6, ``exact._relax``)."""
    rows = b.shape[0]
    relaxed = b.copy()
    top = 0
    for r in range(rows):
        top = max(top, level[r])
    gg, bb, shift = np.empty((rows, 2)), np.empty(rows), np.empty(rows)
    for lvl in range(top + 1):
        used, need, any_row = 0, 0.0, False
        for r in range(rows):
            if level[r] <= lvl:
                gg[used, 0], gg[used, 1], bb[used] = g[r, 0], g[r, 1], relaxed[r]
                shift[used] = weight[r] if level[r] == lvl else 0.0
                if level[r] == lvl:
                    # a unit row is violated by at most 2 v + max(-b, 0) in the disc
                    need = max(need, (2.0 * v + max(-b[r], 0.0)) / weight[r])
                    any_row = True
                used += 1
        if not any_row:
            continue
        slack = _min_level_slack(gg[:used], bb[:used], shift[:used], v, need, cands)
        pad = 2.0 * FEAS_TOL * (1.0 + v) if slack > 0.0 else 0.0
        for r in range(rows):
            if level[r] == lvl:
                relaxed[r] = relaxed[r] + slack * weight[r] + pad
    return relaxed


@njit(cache=True, nogil=True)
def _finite_rows(G: FloatArray, b: FloatArray, count: int) -> bool:
    """Every row's normal and rhs finite."""
    for r in range(count):
        if not (np.isfinite(G[r, 0]) and np.isfinite(G[r, 1]) and np.isfinite(b[r])):
            return False
    return True


@njit(cache=True, nogil=True)
def _solve_robot(
    ux: float,
    uy: float,
    v: float,
    G: FloatArray,
    b: FloatArray,
    kind: IntArray,
    index: IntArray,
    weight: FloatArray,
    level: IntArray,
    count: int,
    normals: FloatArray,
    scratch: FloatArray,
    rows: IntArray,
    cands: FloatArray,
    relaxed_kinds: BoolArray,
    relaxed_tasks: BoolArray,
) -> tuple[float, float, int, float]:
    """Eq. 19 for one robot as ``solve_exact`` solves it: u, status and the largest slack.

    Rows are normalised (``exact.normalise_rows``: rows with a vanishing normal do not constrain
    u and count max(-b, 0) as slack); an empty set is relaxed level by level (§6); the kinds and
    tasks of the relaxed rows are flagged in ``relaxed_kinds`` and ``relaxed_tasks``.
    ``normals`` ``(R, 2)``, ``scratch`` ``(3, R)`` and ``rows`` ``(2, R)`` are work space for
    at least ``count`` rows.
    """
    relaxed_kinds[:] = False
    relaxed_tasks[:] = False
    if not (np.isfinite(ux) and np.isfinite(uy) and np.isfinite(v) and v > 0.0) or not _finite_rows(
        G, b, count
    ):
        return np.nan, np.nan, _INVALID, 0.0
    g, bn, wt, zero_slack = normals, scratch[0], scratch[1], scratch[2]
    lv, row = rows[0], rows[1]  # the live rows' levels and slots
    zero_slack[:count] = 0.0
    live = 0
    for r in range(count):
        norm = np.sqrt(G[r, 0] * G[r, 0] + G[r, 1] * G[r, 1])
        if norm > 1e-12 * (1.0 + abs(b[r])):
            g[live, 0], g[live, 1], bn[live] = G[r, 0] / norm, G[r, 1] / norm, b[r] / norm
            lv[live], wt[live], row[live] = level[r], weight[r], r
            live += 1
        else:
            zero_slack[r] = max(-b[r], 0.0)
    g, bn = g[:live], bn[:live]
    status = _OK
    u0, u1, found = _project_one(ux, uy, g, bn, v, cands)
    if not found:
        rb = _relax(g, bn, lv[:live], wt[:live], v, cands)
        u0, u1, ok = _project_one(ux, uy, g, rb, v, cands)
        if not ok:
            u0, u1, ok_zero = _project_one(0.0, 0.0, g, rb, v, cands)
            if not ok_zero:
                u0, u1, status = 0.0, 0.0, _FALLBACK
    slack = zero_slack
    for q in range(live):
        slack[row[q]] = max(g[q, 0] * u0 + g[q, 1] * u1 - bn[q], 0.0) + 0.0
    tol = FEAS_TOL * (1.0 + v)
    largest, relaxed = 0.0, False
    for r in range(count):
        largest = max(largest, slack[r])
        if slack[r] > tol:
            relaxed = True
            relaxed_kinds[kind[r]] = True
            if kind[r] == _DEADLINE:
                relaxed_tasks[index[r]] = True
    if status == _OK and relaxed:
        status = _RELAXED
    return u0, u1, status, largest


@njit(cache=True, nogil=True)
def filter_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """Reference (eq. 13) and filtered (eq. 19) velocities of copy ``e`` at the old state ``s``.

    Reads ``out.action[e]`` (the clipped actions); writes ``out.u_ref[e]`` (not zeroed for
    failed robots), ``out.u_filter[e]`` (exactly zero for failed robots, which get a zero
    reference and no rows, docs/model.md §9.1; NaN where the input is not finite),
    ``out.status[e]``, ``out.slack[e]`` (the largest row slack), ``out.relaxed[e]`` (relaxed row
    kinds) and ``out.deadline_relaxed[e]`` (tasks whose deadline row was relaxed).
    """
    n, n_tasks = c.radius.shape[0], c.deadline.shape[0]
    p = np.empty((n, 2))
    h_task, unit = np.empty((n_tasks, n)), np.empty((n_tasks, n, 2))
    _control_points(c, s, e, p)
    _deadline(c, s.t[e], p, h_task, unit)
    u_ref = out.u_ref[e]
    _reference(c, s, e, unit, out.action[e], u_ref)
    rows = c.obstacle_radius.shape[0] + n + 1 + 6 + n_tasks
    G, b, weight = np.empty((rows, 2)), np.empty(rows), np.empty(rows)
    kind, index = np.empty(rows, dtype=np.int64), np.empty(rows, dtype=np.int64)
    level = np.empty(rows, dtype=np.int64)
    key, order = np.empty(n_tasks), np.empty(n_tasks, dtype=np.int64)
    rank = np.empty(n_tasks, dtype=np.int64)
    normals, scratch = np.empty((rows, 2)), np.empty((3, rows))
    work = np.empty((2, rows), dtype=np.int64)
    cands = np.empty((1, 2))
    for i in range(n):
        if s.failed[e, i]:
            count, ux, uy = 0, 0.0, 0.0
        else:
            for m in range(n_tasks):
                key[m] = -s.alpha[e, m, i] + c.deadline_key[m]
            _ranks(key, order, rank)
            count = _assemble_robot(
                c, s, e, i, p, h_task, unit, rank, G, b, kind, index, weight, level
            )
            ux, uy = u_ref[i, 0], u_ref[i, 1]
        size = 1 + 3 * count + count * (count - 1) // 2
        if cands.shape[0] < size:
            cands = np.empty((size, 2))
        u0, u1, status, largest = _solve_robot(
            ux,
            uy,
            c.disc[i],
            G,
            b,
            kind,
            index,
            weight,
            level,
            count,
            normals,
            scratch,
            work,
            cands,
            out.relaxed[e, i],
            out.deadline_relaxed[e, i],
        )
        failed = s.failed[e, i]
        out.u_filter[e, i, 0] = 0.0 if failed else u0
        out.u_filter[e, i, 1] = 0.0 if failed else u1
        out.status[e, i], out.slack[e, i] = status, largest
