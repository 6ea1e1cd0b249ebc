"""Exact batched solver for the 2-D projection onto half-planes intersected with a disc.

The minimiser of |u - u_ref|^2 over a convex set in the plane has at most two active constraints,
so it is one of finitely many candidates: u_ref itself, its radial projection onto the disc, its
foot on each row's line, each row-line/circle intersection and each pairwise line intersection.
The solver enumerates them for all problems at once, keeps the feasible ones and takes the
closest. An empty feasible set is detected exactly (no candidate is feasible).

Relaxation (SPEC 6): when the set is empty, levels are relaxed in priority order. For each level
the smallest uniform slack s (speed units, rows normalised to unit normals) that makes that level
feasible together with the higher-priority levels is found by bisection on the exact
feasibility test; then u_ref is projected onto the relaxed set.
"""

from __future__ import annotations

import numpy as np

from ..types import BoolArray, FloatArray
from .problem import FilterProblem, FilterResult, Status

__all__ = ["FEAS_TOL", "normalise_rows", "project", "solve_exact"]

FEAS_TOL = 1e-9  # feasibility tolerance, relative to v_max
_BISECTIONS = 60


def normalise_rows(problem: FilterProblem) -> tuple[FloatArray, FloatArray, BoolArray, FloatArray]:
    """Unit row normals, scaled rhs, rows that constrain u, and the slack of zero rows."""
    norm = np.sqrt(np.sum(problem.G**2, axis=-1))
    live = problem.valid & (norm > 1e-12 * (1.0 + np.abs(problem.b)))
    scale = np.where(live, norm, 1.0)
    with np.errstate(invalid="ignore"):
        g = np.where(live[..., None], problem.G / scale[..., None], 0.0)
        b = np.where(live, problem.b / scale, np.inf)
    zero_slack = np.where(problem.valid & ~live, np.maximum(-problem.b, 0.0), 0.0)
    return g, b, live, zero_slack


def _candidates(u_ref: FloatArray, g: FloatArray, b: FloatArray, v: FloatArray) -> FloatArray:
    """All candidate minimisers ``(P, C, 2)``; impossible ones are NaN."""
    _p, r = b.shape
    norm = np.sqrt(np.sum(u_ref**2, axis=-1))
    radial = u_ref * np.minimum(1.0, v / np.where(norm > 0.0, norm, 1.0))[:, None]
    viol = np.einsum("prk,pk->pr", g, u_ref) - b
    foot = u_ref[:, None, :] - viol[..., None] * g
    perp = np.stack([-g[..., 1], g[..., 0]], axis=-1)
    chord2 = v[:, None] ** 2 - b**2
    graze = -4.0 * FEAS_TOL * ((1.0 + v) * v)[:, None]  # tangent lines within tolerance
    chord = np.sqrt(np.where(chord2 >= graze, np.maximum(chord2, 0.0), np.nan))[..., None]
    base = b[..., None] * g
    iu, ju = np.triu_indices(r, k=1)
    gi, gj, bi, bj = g[:, iu], g[:, ju], b[:, iu], b[:, ju]
    det = gi[..., 0] * gj[..., 1] - gi[..., 1] * gj[..., 0]
    det = np.where(np.abs(det) > 1e-12, det, np.nan)
    vx = (bi * gj[..., 1] - bj * gi[..., 1]) / det
    vy = (gi[..., 0] * bj - gj[..., 0] * bi) / det
    return np.concatenate(
        [
            u_ref[:, None, :],
            radial[:, None, :],
            foot,
            base + chord * perp,
            base - chord * perp,
            np.stack([vx, vy], axis=-1),
        ],
        axis=1,
    )


def project(
    u_ref: FloatArray, g: FloatArray, b: FloatArray, v: FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Project ``u_ref`` onto {g u <= b} ∩ {|u| <= v}; rows must have unit normals.

    Rows that do not constrain u carry ``g = 0, b = +inf``. Returns the projection ``(P, 2)``
    and whether the set is non-empty ``(P,)`` (the projection is NaN where it is empty).
    """
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        cand = _candidates(u_ref, g, b, v)
        tol = FEAS_TOL * (1.0 + v)
        rows_ok = np.all(
            np.einsum("pck,prk->pcr", cand, g) - b[:, None, :] <= tol[:, None, None], axis=-1
        )
        disc_ok = np.sum(cand**2, axis=-1) <= ((v + tol) ** 2)[:, None]
        feasible = rows_ok & disc_ok
        dist = np.where(feasible, np.sum((cand - u_ref[:, None, :]) ** 2, axis=-1), np.inf)
    best = np.argmin(dist, axis=1)
    found = np.isfinite(dist[np.arange(len(best)), best])
    u = cand[np.arange(len(best)), best]
    return np.where(found[:, None], u, np.nan), found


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
    """Lexicographic minimal-slack rhs for infeasible problems (SPEC 6 priority order)."""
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


def solve_exact(problem: FilterProblem) -> FilterResult:
    """Solve a batch exactly; infeasible problems come back ``relaxed`` with minimal slack."""
    g, b, live, zero_slack = normalise_rows(problem)
    v = problem.v_max
    finite = (
        np.all(np.isfinite(problem.u_ref), axis=-1)
        & np.isfinite(v)
        & (v > 0.0)
        & np.all(np.isfinite(problem.G).all(axis=-1) | ~problem.valid, axis=-1)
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
    status = np.where(np.any(relaxed, axis=-1), Status.RELAXED, Status.OK)
    if np.any(bad):
        status = np.where(unsolved, Status.FALLBACK, status)
    status = np.where(finite, status, Status.INVALID_INPUT)
    u = np.where(finite[:, None], u, np.nan)
    return FilterResult(
        u=u, status=status.astype(np.int64), slack=slack, relaxed=relaxed, problem=problem
    )
