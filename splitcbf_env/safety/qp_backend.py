"""A second backend: the same problems solved one by one through qpsolvers (OSQP by default).

The speed disc becomes the circumscribed regular polygon with ``POLYGON_SIDES`` faces
(``cos(theta_k) u_x + sin(theta_k) u_y <= v``), so a solution may exceed ``v_max`` by at most the
factor ``1 / cos(pi / POLYGON_SIDES)`` (``POLYGON_ERROR`` = 3.0e-4 relative for 128 sides) and differs
from the exact disc solution by about that much. Tolerances are tight (eps 1e-9, polishing) and
every solution is re-verified; a problem whose solution fails verification is answered by the
exact solver with status ``fallback``. Empty sets are relaxed level by level (SPEC 6): for each
level a small QP in (u, s) minimises s^2 + 1e-8 |u - u_ref|^2 with that level's rows shifted by s.
"""

from __future__ import annotations

import numpy as np
import qpsolvers

from ..types import FloatArray
from .exact import FEAS_TOL, normalise_rows, solve_exact
from .problem import LEVEL_OF_KIND, FilterProblem, FilterResult, Status

__all__ = ["POLYGON_ERROR", "POLYGON_SIDES", "solve_qpsolvers"]

POLYGON_SIDES = 128
POLYGON_ERROR = 1.0 / np.cos(np.pi / POLYGON_SIDES) - 1.0
_ANGLES = 2.0 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
_POLY = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=-1)
_VERIFY_TOL = 1e-6


def _solve(
    P: FloatArray, q: FloatArray, G: FloatArray, h: FloatArray, solver: str
) -> FloatArray | None:
    """One QP through qpsolvers with explicit, tight settings; ``None`` when not found."""
    opts: dict[str, object] = {}
    if solver == "osqp":
        opts = {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 20000,
                "adaptive_rho_interval": 25, "raise_error": False}
    sol = qpsolvers.solve_problem(qpsolvers.Problem(P, q, G, h), solver=solver, verbose=False,
                                  **opts)
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return None
    return np.asarray(sol.x, dtype=np.float64)


def _level_slack(
    u_ref: FloatArray, rows: tuple[FloatArray, FloatArray], shift: FloatArray, v: float,
    solver: str,
) -> float:
    """Minimal slack s with rows shifted by ``s * shift`` (0 for higher-priority rows)."""
    g, b = rows
    P = np.diag([2e-8, 2e-8, 2.0])
    q = np.concatenate([-2e-8 * u_ref, [0.0]])
    G = np.vstack([np.column_stack([g, -shift]), np.column_stack([_POLY, np.zeros(len(_POLY))]),
                   [[0.0, 0.0, -1.0]]])
    h = np.concatenate([b, np.full(len(_POLY), v), [0.0]])
    x = _solve(P, q, G, h, solver)
    return float("nan") if x is None else max(float(x[2]), 0.0)


def _one(u_ref: FloatArray, g: FloatArray, b: FloatArray, level: FloatArray, weight: FloatArray,
         v: float, solver: str) -> FloatArray | None:
    rb = b.copy()
    G_all = np.vstack([g, _POLY])
    P, q = 2.0 * np.eye(2), -2.0 * u_ref
    x = _solve(P, q, G_all, np.concatenate([rb, np.full(len(_POLY), v)]), solver)
    if x is not None:
        return x
    for lvl in range(int(LEVEL_OF_KIND.max()) + 1):
        use = level <= lvl
        shift = np.where(level[use] == lvl, weight[use], 0.0)
        s = _level_slack(u_ref, (g[use], rb[use]), shift, v, solver)
        if not np.isfinite(s):
            return None
        at = level == lvl
        rb[at] += s * (1.0 + 1e-9) * weight[at] + FEAS_TOL * v
    return _solve(P, q, G_all, np.concatenate([rb, np.full(len(_POLY), v)]), solver)


def _verified(u: FloatArray | None, g: FloatArray, b: FloatArray, v: float,
              relaxed_b: FloatArray) -> bool:
    if u is None:
        return False
    bound = np.maximum(relaxed_b - b, 0.0) + POLYGON_ERROR * v + _VERIFY_TOL * (1.0 + v)
    rows_ok = np.all(g @ u - b <= bound)
    return bool(rows_ok and np.linalg.norm(u) <= v * (1.0 + POLYGON_ERROR) + _VERIFY_TOL)


def solve_qpsolvers(problem: FilterProblem, solver: str = "osqp") -> FilterResult:
    """Solve every problem with ``qpsolvers.solve_problem``; same result type as the exact solver.

    Args:
        problem: the batch to solve.
        solver: any solver name in ``qpsolvers.available_solvers``.
    """
    if solver not in qpsolvers.available_solvers:
        raise ValueError(f"qpsolvers solver {solver!r} is not installed; available: "
                         f"{qpsolvers.available_solvers}")
    exact = solve_exact(problem)
    g, b, live, zero_slack = normalise_rows(problem)
    level = LEVEL_OF_KIND[problem.kind]
    u = exact.u.copy()
    status = exact.status.copy()
    for p in np.flatnonzero(exact.status != Status.INVALID_INPUT):
        rows = live[p]
        v = float(problem.v_max[p])
        x = _one(problem.u_ref[p], g[p, rows], b[p, rows], level[p, rows],
                 problem.weight[p, rows], v, solver)
        slack_bound = b[p, rows] + exact.slack[p, rows]
        if _verified(x, g[p, rows], b[p, rows], v, slack_bound) and x is not None:
            u[p] = x
        else:
            status[p] = Status.FALLBACK
    slack = np.where(live, np.maximum(np.einsum("prk,pk->pr", g, np.nan_to_num(u)) - b, 0.0), 0.0)
    slack = slack + zero_slack
    relaxed = slack > _VERIFY_TOL * (1.0 + problem.v_max)[:, None]
    keep = (status == Status.FALLBACK) | (status == Status.INVALID_INPUT)
    status = np.where(keep, status, np.where(np.any(relaxed, axis=-1), Status.RELAXED, Status.OK))
    return FilterResult(u=u, status=status, slack=slack, relaxed=relaxed, problem=problem)
