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

from ..core.compiled import kernel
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


@kernel(error_model="numpy")
def _kappa(code: int, gain: float, r: float) -> float:
    """Extended class-K function (docs/model.md §3): g r, g r|r| or g r^3 (``layout.CLASS_K``)."""
    if code == 0:
        return gain * r
    if code == 1:
        return gain * r * abs(r)
    return gain * math.pow(r, 3.0)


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
def _min_level_slack(
    g: FloatArray, b: FloatArray, shift: FloatArray, v: float, hi: float, cands: FloatArray
) -> float:
    """Smallest s in [0, hi] with {g u <= b + s shift} ∩ disc non-empty (bisection, docs/model.md §6)."""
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


@kernel(error_model="numpy")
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


@kernel(error_model="numpy")
def _solve_robot(
    ux: float,
    uy: float,
    v: float,
    rows: FloatArray,
    levels: IntArray,
    count: int,
    normals: FloatArray,
    work: FloatArray,
    slots: IntArray,
    cands: FloatArray,
) -> tuple[float, float, int]:
    """Eq. 19 for one robot as ``solve_exact`` solves it: u and the status (OK or FALLBACK).

    ``rows`` ``(R, 4)`` holds each row's normal, rhs and weight and ``levels`` ``(R,)`` its
    level. The rows are normalised (``exact.normalise_rows``: a row with a vanishing normal
    does not constrain u and counts max(-b, 0) as its slack), an empty set is relaxed level by
    level (docs/model.md §6) and each row's slack is left in ``work[2]``. ``normals``
    ``(R, 2)``, ``work`` ``(3, R)`` and ``slots`` ``(2, R)`` are work space for ``count`` rows;
    ``cands`` holds the candidates of ``count`` rows.
    """
    g, bn, wt, slack = normals, work[0], work[1], work[2]
    lv, slot = slots[0], slots[1]  # the live rows' levels and slots
    live = 0
    for r in range(count):
        gx, gy, b = rows[r, 0], rows[r, 1], rows[r, 2]
        norm = np.sqrt(gx * gx + gy * gy)
        slack[r] = 0.0
        if norm > 1e-12 * (1.0 + abs(b)):
            g[live, 0], g[live, 1], bn[live] = gx / norm, gy / norm, b / norm
            lv[live], wt[live], slot[live] = levels[r], rows[r, 3], r
            live += 1
        else:
            slack[r] = max(-b, 0.0)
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
    for q in range(live):
        slack[slot[q]] = max(g[q, 0] * u0 + g[q, 1] * u1 - bn[q], 0.0) + 0.0
    return u0, u1, status


@kernel(error_model="numpy")
def filter_copy(c: Consts, s: State, e: int, out: Step, reference: bool = True) -> None:
    """Reference (eq. 13) and filtered (eq. 19) velocities of copy ``e`` at the old state ``s``.

    Reads ``out.action[e]`` (the clipped actions); writes ``out.u_ref[e]`` (not zeroed for
    failed robots), ``out.u_filter[e]`` (exactly zero for failed robots, which get a zero
    reference and no rows, docs/model.md §9.1; NaN where the input is not finite),
    ``out.status[e]``, ``out.slack[e]`` (the largest row slack), ``out.relaxed[e]`` (relaxed row
    kinds) and ``out.deadline_relaxed[e]`` (tasks whose deadline row was relaxed). Without
    ``reference``, ``out.u_ref[e]`` is the caller's reference and is filtered as it is.

    Each robot's rows G u <= b (eq. 17, docs/model.md §4, §9) come in ``assemble``'s order:
    obstacles, robots, connectivity, the input polygon, deadlines. They are built in this
    function's own loop: a helper taking the named tuples would pay their reference counts
    at every call.
    """
    n, n_tasks, n_obs = c.radius.shape[0], c.deadline.shape[0], c.obstacle_radius.shape[0]
    x, heading, alpha, failed, t = s.x[e], s.heading[e], s.alpha[e], s.failed[e], s.t[e]
    pending = np.empty(n_tasks, dtype=np.bool_)
    for m in range(n_tasks):
        pending[m] = not (s.satisfied[e, m] or s.missed[e, m])
    p = np.empty((n, 2))
    h_task, unit = np.empty((n_tasks, n)), np.empty((n_tasks, n, 2))
    _control_points(x, heading, c.lookahead, c.any_unicycle, p)
    _deadline(c.task_center, c.task_radius, c.deadline, c.lookahead, c.speed, t, p, h_task, unit)
    u_ref, act = out.u_ref[e], out.action[e]
    if reference:
        _reference(c.v_max, c.speed, c.velocity_mode, c.p1, c.p2, alpha, pending, unit, act, u_ref)
    obs = np.empty((n_obs, 2))  # o_k(t) = o_k + v_k t (docs/model.md §9.3)
    for k in range(n_obs):
        obs[k, 0] = c.obstacle_center[k, 0] + c.obstacle_velocity[k, 0] * t
        obs[k, 1] = c.obstacle_center[k, 1] + c.obstacle_velocity[k, 1] * t
    width = n_obs + n + 1 + 6 + n_tasks
    rows, levels = np.empty((width, 4)), np.empty(width, dtype=np.int64)
    kind, index = np.empty(width, dtype=np.int64), np.empty(width, dtype=np.int64)
    normals, work = np.empty((width, 2)), np.empty((3, width))
    slots = np.empty((2, width), dtype=np.int64)
    key, order = np.empty(n_tasks), np.empty(n_tasks, dtype=np.int64)
    rank = np.empty(n_tasks, dtype=np.int64)
    cands = np.empty((1, 2))
    code, gain, sense = c.class_k, c.gain, c.sense
    for i in range(n):
        count = 0
        if not failed[i]:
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
                rows[count, 0], rows[count, 1] = -gx, -gy
                rows[count, 2], rows[count, 3] = _kappa(code, gain, h) + h_t, 1.0
                kind[count], index[count], levels[count] = _OBSTACLE, k, _LEVEL_OBSTACLE
                count += 1
            for j in range(n):  # kappa(h) / 2, in full against a failed robot (§9.1)
                if j == i:
                    continue
                cx, cy = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
                gap = np.sqrt(cx * cx + cy * cy) - (rad_i + c.radius[j])
                if not gap + rad_i <= sense:
                    continue
                dx, dy = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
                reach = reach_i + (c.radius[j] + c.lookahead[j])
                h = dx * dx + dy * dy - reach * reach
                rows[count, 0], rows[count, 1] = -(2.0 * dx), -(2.0 * dy)
                share = 1.0 if failed[j] else 0.5
                rows[count, 2], rows[count, 3] = _kappa(code, gain, h) * share, 1.0
                kind[count], index[count], levels[count] = _ROBOT, j, _LEVEL_ROBOT
                count += 1
            if c.has_conn:  # h_0 = (r_0 - l)^2 - |p - x_0|^2
                dx, dy = p[i, 0] - c.conn_center[0], p[i, 1] - c.conn_center[1]
                r0 = c.conn_radius - c.lookahead[i]
                rows[count, 0], rows[count, 1] = -(-2.0 * dx), -(-2.0 * dy)
                rows[count, 2] = _kappa(code, gain, r0 * r0 - (dx * dx + dy * dy))
                rows[count, 3] = 1.0
                kind[count], index[count], levels[count] = _CONNECTIVITY, 0, _LEVEL_CONNECTIVITY
                count += 1
            if c.unicycle[i]:  # core/unicycle.py: input_rows, body normals turned by theta
                cos, sin = math.cos(heading[i]), math.sin(heading[i])
                half = c.turn_half[i]
                for r in range(6):
                    bx = (1.0, 1.0, -1.0, -1.0, 0.0, 0.0)[r]
                    by = (half, -half, half, -half, 1.0, -1.0)[r]
                    rows[count, 0], rows[count, 1] = cos * bx - sin * by, sin * bx + cos * by
                    rows[count, 2] = c.v_max[i] if r < 4 else c.turn_ymax[i]
                    rows[count, 3] = 1.0
                    kind[count], index[count], levels[count] = _INPUT, r, _LEVEL_INPUT
                    count += 1
            for m in range(n_tasks):  # level 2 + rank by (-alpha, deadline), stable
                key[m] = -alpha[m, i] + c.deadline_key[m]
            _ranks(key, order, rank)
            for m in range(n_tasks):  # (alpha / v) n^T u <= kappa(alpha (h - eps - dt)) - alpha
                a = alpha[m, i]
                if not (pending[m] and a > 0.0):
                    continue
                rows[count, 0] = a * unit[m, i, 0] / c.speed[i]
                rows[count, 1] = a * unit[m, i, 1] / c.speed[i]
                rows[count, 2] = _kappa(code, gain, a * (h_task[m, i] - c.margin - c.dt)) - a
                rows[count, 3] = 1.0 / a
                kind[count], index[count] = _DEADLINE, m
                levels[count] = _LEVEL_DEADLINE + rank[m]
                count += 1
        ux, uy = (0.0, 0.0) if failed[i] else (u_ref[i, 0], u_ref[i, 1])
        v = c.disc[i]
        finite = np.isfinite(ux) and np.isfinite(uy) and np.isfinite(v) and v > 0.0
        for r in range(count):
            finite = finite and np.isfinite(rows[r, 0]) and np.isfinite(rows[r, 1])
            finite = finite and np.isfinite(rows[r, 2])
        out.relaxed[e, i, :] = False
        out.deadline_relaxed[e, i, :] = False
        if not finite:  # the input is not finite: no solve, NaN velocity
            out.u_filter[e, i, 0] = out.u_filter[e, i, 1] = 0.0 if failed[i] else np.nan
            out.status[e, i], out.slack[e, i] = _INVALID, 0.0
            continue
        size = 1 + 3 * count + count * (count - 1) // 2
        if cands.shape[0] < size:
            cands = np.empty((size, 2))
        u0, u1, status = _solve_robot(ux, uy, v, rows, levels, count, normals, work, slots, cands)
        largest, tol = 0.0, FEAS_TOL * (1.0 + v)
        for r in range(count):
            slack = work[2, r]
            largest = max(largest, slack)
            if slack > tol:
                out.relaxed[e, i, kind[r]] = True
                if kind[r] == _DEADLINE:
                    out.deadline_relaxed[e, i, index[r]] = True
                if status == _OK:
                    status = _RELAXED
        out.u_filter[e, i, 0] = 0.0 if failed[i] else u0
        out.u_filter[e, i, 1] = 0.0 if failed[i] else u1
        out.status[e, i], out.slack[e, i] = status, largest
