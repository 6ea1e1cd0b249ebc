"""The splitting protocol: coefficients alpha_{m,i} that share task m's deadline (paper eq. 8-11).

Arrays are ``(B, M, N)``. The invariants of docs/model.md §3 hold after every call, to
floating-point precision: ``0 <= alpha <= 1``, ``sum_i alpha = 1`` over the robots that can still
serve the task (``active``), and ``alpha = 0`` elsewhere.

Update rule (eq. 9-10, fixed as docs/model.md §3 explains): with W = alpha * h and gamma_i = [0 < alpha_i < 1],
``alpha_i += dt * beta * gamma_i * sum_{j: gamma_j = 1} (W_i - W_j)``, i.e. differences are summed
only over unsaturated robots, so the step conserves the sum; then the result is projected onto
the simplex over the active robots (which also renormalises when a robot leaves its safe set).
A share at or below :data:`SHARE_TOL` counts as 0: it is saturated in the switch, and the
global update sets it to 0 and renormalises, so a rounding residue never changes gamma.

``handover`` protocol (the default): during that projection the two active robots with the largest
h keep at least ``floor_share``, so the runner-up keeps its own deadline barrier and can take
over when the leader is blocked (docs/model.md §3, "Hand-over"). ``paper`` uses no floor.

Under limited communication (docs/model.md §9.2) the compiled local update replaces the global
projection by exchanges over the links of the step: every transfer is pairwise, so the team's
total share (coefficients plus ``held`` shares) is conserved exactly.
"""

from __future__ import annotations

import numpy as np

from ..types import FloatArray

__all__ = [
    "SHARE_TOL",
    "init_alpha",
]

SHARE_TOL = 1e-12
"""Shares at or below this are rounding residues and count as 0 (docs/model.md §3)."""


def init_alpha(h: FloatArray) -> FloatArray:
    """Eq. 11: alpha_i = h_i / sum_{j in S} h_j for robots with h_i > 0, else 0."""
    pos = np.where(h > 0.0, h, 0.0)
    total = np.sum(pos, axis=-1, keepdims=True)
    return np.divide(pos, total, out=np.zeros_like(pos), where=total > 0.0)
