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
from ..types import BoolArray, FloatArray
from .problem import FilterProblem, FilterResult, FilterStatus

__all__ = ["FEAS_TOL", "normalise_rows", "project", "solve_exact"]

FEAS_TOL = 1e-9  # feasibility tolerance, relative to v_max
_BISECTIONS = 60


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


def _min_level_slack(
    g: FloatArray, b: FloatArray, shift: FloatArray, v: FloatArray, hi: FloatArray
) -> FloatArray:
    """Smallest s in [0, hi] with {g u <= b + s shift} ∩ disc non-empty (bisection)."""
    lo = np.zeros_like(hi)
    zero = np.zeros((len(v), 2))
    _, ok0 = project(zero, g, b, v)
    hi = np.where(ok0, 0.0, hi)
    for _ in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        _, ok = project(zero, g, b + mid[:, None] * shift, v)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    return hi


def _relax(
    g: FloatArray,
    b: FloatArray,
    live: BoolArray,
    level: FloatArray,
    weight: FloatArray,
    v: FloatArray,
) -> FloatArray:
    """Lexicographic minimal-slack rhs for infeasible problems (docs/model.md §6 priority order)."""
    relaxed_b = b.copy()
    for lvl in range(int(np.max(np.where(live, level, 0), initial=0)) + 1):
        rows = live & (level == lvl)
        if not np.any(rows):
            continue
        use = live & (level <= lvl)
        bb = np.where(use, relaxed_b, np.inf)
        gg = np.where(use[..., None], g, 0.0)
        shift = np.where(rows, weight, 0.0)
        # Any u in the disc violates a unit row by at most v - b: bound the level's slack by that.
        need = np.where(
            rows, (2.0 * v[:, None] + np.maximum(-b, 0.0)) / np.where(rows, weight, 1.0), 0.0
        )
        s = _min_level_slack(gg, bb, shift, v, np.max(need, axis=-1))
        # bisection accepts sets that are non-empty only within FEAS_TOL; widen by twice that so
        # the higher-priority rows hold exactly at the final projection
        pad = np.where(rows & (s > 0.0)[:, None], 2.0 * FEAS_TOL * (1.0 + v)[:, None], 0.0)
        relaxed_b = relaxed_b + s[:, None] * shift + pad
    return relaxed_b


def _finite_pairs(a: FloatArray) -> BoolArray:
    """Both entries of the last axis (length 2) finite."""
    return np.isfinite(a[..., 0]) & np.isfinite(a[..., 1])


def solve_exact(problem: FilterProblem) -> FilterResult:
    """Solve a batch exactly; infeasible problems come back ``relaxed`` with minimal slack."""
    g, b, live, zero_slack = normalise_rows(problem)
    v = problem.v_max
    finite = (
        _finite_pairs(problem.u_ref)
        & np.isfinite(v)
        & (v > 0.0)
        & np.all(_finite_pairs(problem.G) | ~problem.valid, axis=-1)
        & np.all(np.isfinite(problem.b) | ~problem.valid, axis=-1)
    )
    u_ref = np.where(finite[:, None], problem.u_ref, 0.0)
    vv = np.where(finite, v, 1.0)
    u, found = project(u_ref, g, b, vv)
    bad = ~found & finite
    if np.any(bad):
        rb = _relax(g[bad], b[bad], live[bad], problem.level[bad], problem.weight[bad], vv[bad])
        u_bad, ok = project(u_ref[bad], g[bad], rb, vv[bad])
        u_zero, ok_zero = project(np.zeros_like(u_bad), g[bad], rb, vv[bad])
        u[bad] = np.where(ok[:, None], u_bad, np.where(ok_zero[:, None], u_zero, 0.0))
        unsolved = np.zeros_like(found)
        unsolved[bad] = ~(ok | ok_zero)
    slack = np.where(live, np.maximum(np.einsum("prk,pk->pr", g, u) - b, 0.0), 0.0) + zero_slack
    slack = np.where(finite[:, None], slack, 0.0)
    relaxed = slack > FEAS_TOL * (1.0 + vv)[:, None]
    status = np.where(np.any(relaxed, axis=-1), FilterStatus.RELAXED, FilterStatus.OK)
    if np.any(bad):
        status = np.where(unsolved, FilterStatus.FALLBACK, status)
    status = np.where(finite, status, FilterStatus.INVALID_INPUT)
    u = np.where(finite[:, None], u, np.nan)
    return FilterResult(
        u=u, status=status.astype(np.int64), slack=slack, relaxed=relaxed, problem=problem
    )
