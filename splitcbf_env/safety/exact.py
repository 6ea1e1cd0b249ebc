"""Exact batched solver for the 2-D projection onto half-planes intersected with a disc.

The minimiser of |u - u_ref|^2 over a convex set in the plane has at most two active constraints,
so it is one of finitely many candidates: u_ref itself, its radial projection onto the disc, its
foot on each row's line, each row-line/circle intersection and each pairwise line intersection.
The solver (compiled with numba) returns u_ref at once when it is feasible, otherwise enumerates
the candidates, keeps the feasible ones and takes the closest. An empty feasible set is detected
exactly (no candidate is feasible).

Relaxation (docs/model.md §6): when the set is empty, levels are relaxed in priority order. For each level
the smallest uniform slack s (speed units, rows normalised to unit normals) that makes that level
feasible together with the higher-priority levels is found by bisection on the exact
feasibility test; then u_ref is projected onto the relaxed set.
"""

from __future__ import annotations

import numpy as np

from ..core.barriers import sq_norm
from ..core.compiled import kernel
from ..types import BoolArray, FloatArray, IntArray
from .problem import FilterProblem, FilterResult, FilterStatus

__all__ = [
    "FEAS_TOL",
    "candidates",
    "normalise_rows",
    "project",
    "solve_exact",
    "solve_robot",
]

FEAS_TOL = 1e-9  # feasibility tolerance, relative to v_max
_BISECTIONS = 60
_OK, _RELAXED = int(FilterStatus.OK), int(FilterStatus.RELAXED)
_FALLBACK, _INVALID = int(FilterStatus.FALLBACK), int(FilterStatus.INVALID_INPUT)


def normalise_rows(problem: FilterProblem) -> tuple[FloatArray, FloatArray, BoolArray, FloatArray]:
    """Unit row normals, scaled rhs, rows that constrain u, and the slack of zero rows."""
    norm = np.sqrt(sq_norm(problem.G))
    live = problem.valid & (norm > 1e-12 * (1.0 + np.abs(problem.b)))
    scale = np.where(live, norm, 1.0)
    with np.errstate(invalid="ignore"):
        g = np.where(live[..., None], problem.G / scale[..., None], 0.0)
        b = np.where(live, problem.b / scale, np.inf)
    zero_slack = np.where(problem.valid & ~live, np.maximum(-problem.b, 0.0), 0.0)
    return g, b, live, zero_slack


@kernel()
def _feasible(cx: float, cy: float, g: FloatArray, b: FloatArray, v: float, tol: float) -> bool:
    """Is (cx, cy) in the disc and every finite row, to ``tol``?"""
    if not cx * cx + cy * cy <= (v + tol) * (v + tol):  # written so NaN is infeasible
        return False
    for r in range(b.shape[0]):
        if not g[r, 0] * cx + g[r, 1] * cy - b[r] <= tol:
            return False
    return True


@kernel()
def _project_one(
    ux: float, uy: float, g: FloatArray, b: FloatArray, v: float, cands: FloatArray
) -> tuple[float, float, bool]:
    """Closest feasible candidate to (ux, uy) for one problem with finite rows only.

    ``cands`` is scratch space for at least ``1 + 3 R + R (R - 1) / 2`` candidates.
    """
    tol = FEAS_TOL * (1.0 + v)
    if _feasible(ux, uy, g, b, v, tol):
        return ux, uy, True
    best, bx, by = np.inf, np.nan, np.nan
    norm = np.sqrt(ux * ux + uy * uy)
    count = 0
    if norm > v:
        cands[count, 0], cands[count, 1] = ux * v / norm, uy * v / norm
        count += 1
    graze = -4.0 * FEAS_TOL * (1.0 + v) * v
    for r in range(b.shape[0]):
        gx, gy = g[r, 0], g[r, 1]
        viol = gx * ux + gy * uy - b[r]
        cands[count, 0], cands[count, 1] = ux - viol * gx, uy - viol * gy
        count += 1
        chord2 = v * v - b[r] * b[r]
        if chord2 >= graze:
            c = np.sqrt(max(chord2, 0.0))
            cands[count, 0], cands[count, 1] = b[r] * gx - c * gy, b[r] * gy + c * gx
            cands[count + 1, 0], cands[count + 1, 1] = b[r] * gx + c * gy, b[r] * gy - c * gx
            count += 2
        for q in range(r):
            det = g[q, 0] * gy - g[q, 1] * gx
            if abs(det) > 1e-12:
                cands[count, 0] = (b[q] * gy - b[r] * g[q, 1]) / det
                cands[count, 1] = (g[q, 0] * b[r] - gx * b[q]) / det
                count += 1
    for k in range(count):
        cx, cy = cands[k, 0], cands[k, 1]
        d = (cx - ux) * (cx - ux) + (cy - uy) * (cy - uy)
        if d < best and _feasible(cx, cy, g, b, v, tol):
            best, bx, by = d, cx, cy
    return bx, by, np.isfinite(best)


@kernel()
def _project_batch(
    u_ref: FloatArray, g: FloatArray, b: FloatArray, v: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Loop over problems; each one's finite rows are gathered into scratch buffers first."""
    rows = b.shape[1]
    out = np.empty_like(u_ref)
    found = np.empty(u_ref.shape[0], dtype=np.bool_)
    g_live, b_live = np.empty((rows, 2)), np.empty(rows)
    cands = np.empty((1 + 3 * rows + rows * (rows - 1) // 2, 2))
    for p in range(u_ref.shape[0]):
        m = 0
        for r in range(rows):
            if np.isfinite(b[p, r]):
                g_live[m, 0], g_live[m, 1], b_live[m] = g[p, r, 0], g[p, r, 1], b[p, r]
                m += 1
        out[p, 0], out[p, 1], found[p] = _project_one(
            u_ref[p, 0], u_ref[p, 1], g_live[:m], b_live[:m], v[p], cands
        )
    return out, found


def project(
    u_ref: FloatArray, g: FloatArray, b: FloatArray, v: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Project ``u_ref`` onto {g u <= b} ∩ {|u| <= v}; rows must have unit normals.

    Rows that do not constrain u carry ``g = 0, b = +inf``. Returns the projection ``(P, 2)``
    and whether the set is non-empty ``(P,)`` (the projection is NaN where it is empty).
    Compiled with numba; one loop over problems, so one env and a batch of envs run the same code.
    """
    return _project_batch(
        np.ascontiguousarray(u_ref, dtype=np.float64),
        np.ascontiguousarray(g, dtype=np.float64),
        np.ascontiguousarray(b, dtype=np.float64),
        np.ascontiguousarray(v, dtype=np.float64),
    )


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
    """Lexicographic minimal-slack rhs of unit rows (docs/model.md §6 priority order).

    Level by level (0, 1, ...; level -1 is never relaxed), the smallest uniform slack that makes
    the level feasible with the levels before it, each row shifted by its weight.
    """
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
        # bisection accepts sets that are non-empty only within FEAS_TOL; widen by twice that so
        # the higher-priority rows hold exactly at the final projection
        pad = 2.0 * FEAS_TOL * (1.0 + v) if slack > 0.0 else 0.0
        for r in range(rows):
            if level[r] == lvl:
                relaxed[r] = relaxed[r] + slack * weight[r] + pad
    return relaxed


@kernel()
def candidates(count: int, cands: FloatArray) -> FloatArray:
    """``cands``, or a larger scratch array when ``count`` rows need more candidates."""
    size = 1 + 3 * count + count * (count - 1) // 2
    return cands if cands.shape[0] >= size else np.empty((size, 2))


@kernel(error_model="numpy")
def solve_robot(
    ux: float,
    uy: float,
    v: float,
    G: FloatArray,
    b: FloatArray,
    level: IntArray,
    weight: FloatArray,
    count: int,
    slack: FloatArray,
    relaxed: BoolArray,
    normals: FloatArray,
    work: FloatArray,
    slots: IntArray,
    cands: FloatArray,
) -> tuple[float, float, int]:
    """Eq. 19 for one robot with rows ``G[:count] u <= b[:count]``: u and its status.

    The one exact solver (docs/model.md §5-6). Non-finite input (u_ref, v <= 0 or a row) gives
    NaN and ``INVALID_INPUT``. Rows are normalised; a row with a vanishing normal does not
    constrain u and counts max(-b, 0) as its slack. An empty set is relaxed level by level
    (:func:`_relax`); if even u = 0 is outside the relaxed set, u = 0 with ``FALLBACK``. Each
    row's slack (speed units) goes to ``slack[:count]``, whether it exceeds the tolerance to
    ``relaxed[:count]``; any relaxed row makes an ``OK`` answer ``RELAXED``. ``normals``
    ``(R, 2)``, ``work`` ``(2, R)`` and ``slots`` ``(2, R)`` are scratch for ``R >= count`` rows,
    ``cands`` for their candidates (:func:`candidates`).
    """
    finite = np.isfinite(ux) and np.isfinite(uy) and np.isfinite(v) and v > 0.0
    for r in range(count):
        finite = finite and np.isfinite(G[r, 0]) and np.isfinite(G[r, 1]) and np.isfinite(b[r])
        slack[r], relaxed[r] = 0.0, False
    if not finite:
        return np.nan, np.nan, _INVALID
    g, bn, wt = normals, work[0], work[1]
    lv, slot = slots[0], slots[1]  # the live rows' levels and slots
    live = 0
    for r in range(count):
        gx, gy, br = G[r, 0], G[r, 1], b[r]
        norm = np.sqrt(gx * gx + gy * gy)
        if norm > 1e-12 * (1.0 + abs(br)):
            g[live, 0], g[live, 1], bn[live] = gx / norm, gy / norm, br / norm
            lv[live], wt[live], slot[live] = level[r], weight[r], r
            live += 1
        else:
            slack[r] = max(-br, 0.0)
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
    tol = FEAS_TOL * (1.0 + v)
    for r in range(count):
        relaxed[r] = slack[r] > tol
        if relaxed[r] and status == _OK:
            status = _RELAXED
    return u0, u1, status


@kernel(error_model="numpy")
def _solve_batch(
    u_ref: FloatArray,
    v: FloatArray,
    G: FloatArray,
    b: FloatArray,
    valid: BoolArray,
    level: IntArray,
    weight: FloatArray,
    u: FloatArray,
    status: IntArray,
    slack: FloatArray,
    relaxed: BoolArray,
) -> None:
    """:func:`solve_robot` for every problem, on its valid rows gathered in order."""
    rows = b.shape[1]
    g_p, b_p, w_p = np.empty((rows, 2)), np.empty(rows), np.empty(rows)
    lv_p, at = np.empty(rows, dtype=np.int64), np.empty(rows, dtype=np.int64)
    s_p, r_p = np.empty(rows), np.empty(rows, dtype=np.bool_)
    normals, work = np.empty((rows, 2)), np.empty((2, rows))
    slots = np.empty((2, rows), dtype=np.int64)
    cands = np.empty((1, 2))
    for p in range(u_ref.shape[0]):
        count = 0
        for r in range(rows):
            slack[p, r], relaxed[p, r] = 0.0, False
            if valid[p, r]:
                g_p[count, 0], g_p[count, 1], b_p[count] = G[p, r, 0], G[p, r, 1], b[p, r]
                lv_p[count], w_p[count], at[count] = level[p, r], weight[p, r], r
                count += 1
        cands = candidates(count, cands)
        ux, uy, vp = u_ref[p, 0], u_ref[p, 1], v[p]
        u[p, 0], u[p, 1], status[p] = solve_robot(
            ux, uy, vp, g_p, b_p, lv_p, w_p, count, s_p, r_p, normals, work, slots, cands
        )
        for q in range(count):
            slack[p, at[q]], relaxed[p, at[q]] = s_p[q], r_p[q]


def solve_exact(problem: FilterProblem) -> FilterResult:
    """Solve a batch exactly (:func:`solve_robot` per problem); empty sets come back relaxed."""
    size, rows = problem.b.shape
    u, status = np.empty((size, 2)), np.empty(size, dtype=np.int64)
    slack, relaxed = np.empty((size, rows)), np.empty((size, rows), dtype=bool)
    f8, i8 = np.float64, np.int64
    _solve_batch(
        np.ascontiguousarray(problem.u_ref, dtype=f8),
        np.ascontiguousarray(problem.v_max, dtype=f8),
        np.ascontiguousarray(problem.G, dtype=f8),
        np.ascontiguousarray(problem.b, dtype=f8),
        np.ascontiguousarray(problem.valid, dtype=bool),
        np.ascontiguousarray(problem.level, dtype=i8),
        np.ascontiguousarray(problem.weight, dtype=f8),
        u,
        status,
        slack,
        relaxed,
    )
    return FilterResult(u=u, status=status, slack=slack, relaxed=relaxed, problem=problem)
