"""A Robotarium-style centralized barrier certificate for single integrators (the baseline).

Written from the formulation of Wang, Ames and Egerstedt, "Safety barrier certificates for
collisions-free multirobot systems" (IEEE T-RO 2017), as used by the Robotarium's
``create_si_barrier_certificate``: one QP over all N robots' stacked velocities u (2N variables),

    min_u |u - u_nom|^2
    s.t.  -2 (x_i - x_j)^T (u_i - u_j) <= gamma h_ij   for every pair i < j,
          -v_max <= u <= v_max                          (the speed limit as a box),

with h_ij = |x_i - x_j|^2 - d_s^2. The QP is assembled with numpy every call (no caching) and
solved through qpsolvers: OSQP on sparse CSC matrices, or a dense solver such as quadprog.
"""

from __future__ import annotations

import numpy as np
import qpsolvers
import scipy.sparse as sp

from splitcbf_env.types import FloatArray

__all__ = ["si_barrier_certificate"]


def si_barrier_certificate(
    x: FloatArray,
    u_nom: FloatArray,
    safety_distance: float,
    gamma: float,
    v_max: float,
    solver: str = "osqp",
) -> FloatArray:
    """Safe velocities ``(N, 2)`` closest to ``u_nom`` ``(N, 2)`` at positions ``x`` ``(N, 2)``.

    Args:
        x, u_nom: positions and nominal velocities of the N robots.
        safety_distance: d_s, the smallest allowed centre distance.
        gamma: barrier gain (a linear class-K function).
        v_max: bound on each velocity component.
        solver: a ``qpsolvers`` solver name; ``"osqp"`` gets sparse matrices, others dense.
    """
    n = x.shape[0]
    i, j = np.triu_indices(n, k=1)
    diff = x[i] - x[j]  # (pairs, 2)
    h = np.sum(diff * diff, axis=-1) - safety_distance**2
    pairs = np.arange(len(i))
    rows = np.repeat(pairs, 4)
    cols = np.stack([2 * i, 2 * i + 1, 2 * j, 2 * j + 1], axis=-1).reshape(-1)
    vals = np.concatenate([-2.0 * diff, 2.0 * diff], axis=-1).reshape(-1)
    G = sp.csc_matrix((vals, (rows, cols)), shape=(len(i), 2 * n))
    P = sp.identity(2 * n, format="csc") * 2.0
    q = -2.0 * u_nom.reshape(-1)
    bound = np.full(2 * n, v_max)
    if solver != "osqp":
        G, P = G.toarray(), P.toarray()
    u = qpsolvers.solve_qp(P, q, G, gamma * h, lb=-bound, ub=bound, solver=solver)
    if u is None:
        raise RuntimeError(f"{solver} found no solution of the barrier certificate QP")
    return np.asarray(u).reshape(n, 2)
