"""A second backend: the same problems solved one by one through qpsolvers (OSQP by default).

A QP solver cannot take the speed disc directly, so the disc becomes the circumscribed regular
polygon with ``POLYGON_SIDES`` = 128 faces (``cos(theta_k) u_x + sin(theta_k) u_y <= v``). Its
documented error, with e = 1 / cos(pi / 128) - 1 = 3.0e-4 (``POLYGON_ERROR``):

- a solution may exceed v_max by at most e v_max (radially);
- a solution differs from the exact disc solution by at most ``POLYGON_BOUND`` = sqrt(2e + e^2)
  v_max = 0.0245 v_max (the worst case, a row nearly tangent to the disc); where the disc is not
  active, both solve the same QP and agree to the solver's tolerance.

(Tangent cutting planes or a polygon rotated onto the solution would tighten this, but they stall
OSQP with near-parallel rows; the exact backend is the accurate one.)

Every solution is re-verified against the rows and the disc; a problem whose solution fails
verification, or that the solver cannot solve, is answered by the exact solver with status
``fallback`` (a QP failure). Empty sets are relaxed level by level as in the exact solver (docs/model.md §6):
for each level a QP in (u, s) minimises s^2 + 1e-8 |u - u_ref|^2 with that level's rows shifted by
s times their weight, over the polygon.

OSQP runs with explicit settings (eps 1e-9, polishing, max_iter 200000, adaptive_rho_interval 25,
raise_error False). osqp 1.x prints "Polishing not needed" to the C-level stdout even when not
verbose, so the batch runs with file descriptor 1 pointed at /dev/null.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..types import FloatArray, IntArray
from .exact import FEAS_TOL, normalise_rows, solve_exact
from .problem import FilterProblem, FilterResult, FilterStatus

__all__ = ["POLYGON_BOUND", "POLYGON_ERROR", "POLYGON_SIDES", "check_solver", "solve_qpsolvers"]

POLYGON_SIDES = 128
POLYGON_ERROR = float(1.0 / np.cos(np.pi / POLYGON_SIDES) - 1.0)
POLYGON_BOUND = float(np.sqrt(2.0 * POLYGON_ERROR + POLYGON_ERROR**2))
_ANGLES = 2.0 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
_POLY = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=-1)
_VERIFY_TOL = 1e-6
OSQP_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-9,
    "eps_rel": 1e-9,
    "max_iter": 200000,
    "adaptive_rho_interval": 25,
    "raise_error": False,
    "polishing": True,
}


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send C-level writes to file descriptor 1 to /dev/null (Python's own stdout is flushed)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no real stdout (e.g. some notebooks): nothing to silence
        yield
        return
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


def _solve(
    P: FloatArray,
    q: FloatArray,
    G: FloatArray,
    h: FloatArray,
    solver: str,
    settings: dict[str, Any],
) -> FloatArray | None:
    """One QP through qpsolvers; ``None`` when the solver reports no solution."""
    opts = {**OSQP_SETTINGS, **settings} if solver == "osqp" else settings
    dense = solver not in ("osqp",)
    problem = qpsolvers.Problem(
        P if dense else sp.csc_matrix(P), q, G if dense else sp.csc_matrix(G), h
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # failures are read from the solution, not from warnings
        sol = qpsolvers.solve_problem(problem, solver=solver, verbose=False, **opts)
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return None
    return np.asarray(sol.x, dtype=np.float64)


def _project(
    u_ref: FloatArray, g: FloatArray, b: FloatArray, v: float, solver: str, settings: dict[str, Any]
) -> FloatArray | None:
    """min |u - u_ref|^2 s.t. g u <= b and the polygon of the speed disc."""
    G = np.vstack([g, _POLY])
    return _solve(
        2.0 * np.eye(2),
        -2.0 * u_ref,
        G,
        np.concatenate([b, np.full(len(_POLY), v)]),
        solver,
        settings,
    )


def _level_slack(
    u_ref: FloatArray,
    g: FloatArray,
    b: FloatArray,
    shift: FloatArray,
    v: float,
    solver: str,
    settings: dict[str, Any],
) -> float:
    """Minimal s >= 0 with rows shifted by ``s * shift`` (0 for higher-priority rows)."""
    P = np.diag([2e-8, 2e-8, 2.0])
    q = np.concatenate([-2e-8 * u_ref, [0.0]])
    G = np.vstack(
        [
            np.column_stack([g, -shift]),
            np.column_stack([_POLY, np.zeros(len(_POLY))]),
            [[0.0, 0.0, -1.0]],
        ]
    )
    h = np.concatenate([b, np.full(len(_POLY), v), [0.0]])
    x = _solve(P, q, G, h, solver, settings)
    return float("nan") if x is None else max(float(x[2]), 0.0)


def _one(
    u_ref: FloatArray,
    g: FloatArray,
    b: FloatArray,
    level: FloatArray,
    weight: FloatArray,
    v: float,
    solver: str,
    settings: dict[str, Any],
) -> FloatArray | None:
    x = _project(u_ref, g, b, v, solver, settings)
    if x is not None:
        return x
    rb = b.copy()
    for lvl in range(int(np.max(level, initial=0)) + 1):
        use = level <= lvl
        shift = np.where(level[use] == lvl, weight[use], 0.0)
        if not np.any(shift):
            continue
        s = _level_slack(u_ref, g[use], rb[use], shift, v, solver, settings)
        if not np.isfinite(s):
            return None
        at = level == lvl
        rb[at] += s * (1.0 + 1e-9) * weight[at] + FEAS_TOL * v
    return _project(u_ref, g, rb, v, solver, settings)


def _verified(
    u: FloatArray | None, g: FloatArray, b: FloatArray, v: float, allowed: FloatArray
) -> bool:
    """Rows hold up to the allowed slack and the point is in the disc (both to tolerance)."""
    if u is None:
        return False
    tol = _VERIFY_TOL * (1.0 + v)
    in_disc = np.linalg.norm(u) <= v * (1.0 + POLYGON_ERROR) + tol
    return bool(np.all(g @ u - b <= allowed + tol) and in_disc)


def _solve_into(
    p: int,
    problem: FilterProblem,
    rows_data: tuple[FloatArray, FloatArray, Any],
    exact: FilterResult,
    u: FloatArray,
    status: IntArray,
    solver: str,
    settings: dict[str, Any],
) -> None:
    """Solve problem ``p`` and write its answer (or the fallback status) in place."""
    g, b, live = rows_data
    rows = live[p]
    v = float(problem.v_max[p])
    x = _one(
        problem.u_ref[p],
        g[p, rows],
        b[p, rows],
        problem.level[p, rows],
        problem.weight[p, rows],
        v,
        solver,
        settings,
    )
    # relaxed rows may be violated by the exact solver's slack plus the polygon's effect on the
    # level slacks (the relaxation QPs use the polygon, an outer approximation)
    allowed = exact.slack[p, rows] * (1.0 + 1e-3) + 1e-3 * v * (exact.slack[p, rows] > 0)
    if x is not None and _verified(x, g[p, rows], b[p, rows], v, allowed):
        u[p] = x
    else:
        status[p] = FilterStatus.FALLBACK


def check_solver(solver: str) -> None:
    """Raise ``ValueError`` naming the installed solvers unless ``solver`` is one of them."""
    if solver not in qpsolvers.available_solvers:
        raise ValueError(
            f"qpsolvers solver {solver!r} is not installed; available: "
            f"{qpsolvers.available_solvers}"
        )


def solve_qpsolvers(problem: FilterProblem, solver: str = "osqp", **settings: Any) -> FilterResult:
    """Solve every problem with ``qpsolvers.solve_problem``; same result type as the exact solver.

    Args:
        problem: the batch to solve.
        solver: any name in ``qpsolvers.available_solvers``.
        settings: solver settings overriding the defaults above.
    """
    check_solver(solver)
    exact = solve_exact(problem)
    g, b, live, zero_slack = normalise_rows(problem)
    u = exact.u.copy()
    status = exact.status.copy()
    with _quiet_stdout():
        for p in np.flatnonzero(exact.status != FilterStatus.INVALID_INPUT):
            _solve_into(int(p), problem, (g, b, live), exact, u, status, solver, settings)
    slack = np.where(live, np.maximum(np.einsum("prk,pk->pr", g, np.nan_to_num(u)) - b, 0.0), 0.0)
    slack = slack + zero_slack
    relaxed = slack > _VERIFY_TOL * (1.0 + problem.v_max)[:, None]
    keep = (status == FilterStatus.FALLBACK) | (status == FilterStatus.INVALID_INPUT)
    status = np.where(
        keep, status, np.where(np.any(relaxed, axis=-1), FilterStatus.RELAXED, FilterStatus.OK)
    )
    return FilterResult(u=u, status=status, slack=slack, relaxed=relaxed, problem=problem)
