"""The splitting protocol: coefficients alpha_{m,i} that share task m's deadline (paper eq. 8-11).

Arrays are ``(B, M, N)``. The invariants SPEC.md section 3 requires hold after every call, to
floating-point precision: ``0 <= alpha <= 1``, ``sum_i alpha = 1`` over the robots that can still
serve the task (``active``), and ``alpha = 0`` elsewhere.

Update rule (eq. 9-10, fixed as SPEC 3 suggests): with W = alpha * h and gamma_i = [0 < alpha_i < 1],
``alpha_i += dt * beta * gamma_i * sum_{j: gamma_j = 1} (W_i - W_j)``, i.e. differences are summed
only over unsaturated robots, so the step conserves the sum; then the result is projected onto
the simplex over the active robots (which also renormalises when a robot leaves its safe set).

``handover`` protocol (the default): during that projection the two active robots with the largest
h keep at least ``floor_share``, so the runner-up keeps its own deadline barrier and can take
over when the leader is blocked (SPEC 3, "Hand-over"). ``paper`` uses no floor.
"""

from __future__ import annotations

import numpy as np

from ..types import BoolArray, FloatArray

__all__ = ["handover_floor", "init_alpha", "project_simplex", "update_alpha"]


def init_alpha(h: FloatArray) -> FloatArray:
    """Eq. 11: alpha_i = h_i / sum_{j in S} h_j for robots with h_i > 0, else 0."""
    pos = np.where(h > 0.0, h, 0.0)
    total = np.sum(pos, axis=-1, keepdims=True)
    return np.divide(pos, total, out=np.zeros_like(pos), where=total > 0.0)


def project_simplex(v: FloatArray, mask: BoolArray, lower: FloatArray) -> FloatArray:
    """Euclidean projection onto {a : a >= lower, sum a = 1, a = 0 outside mask} (last axis).

    Rows whose mask is empty project to zero. ``lower`` must be zero outside the mask and sum to
    less than one.
    """
    mass = 1.0 - np.sum(lower, axis=-1, keepdims=True)
    y = np.where(mask, v - lower, -np.inf)
    srt = -np.sort(-y, axis=-1)
    csum = np.cumsum(np.where(np.isfinite(srt), srt, 0.0), axis=-1)
    k = np.arange(1, v.shape[-1] + 1)
    theta_all = (csum - mass) / k
    ok = np.isfinite(srt) & (srt - theta_all > 0.0)
    count = np.maximum(np.sum(ok, axis=-1, keepdims=True), 1)
    theta = np.take_along_axis(theta_all, count - 1, axis=-1)
    out = np.where(mask, np.maximum(y - theta, 0.0) + lower, 0.0)
    return np.where(np.any(mask, axis=-1, keepdims=True), out, 0.0)


def handover_floor(h: FloatArray, active: BoolArray, floor_share: float) -> FloatArray:
    """Lower bounds: ``floor_share`` for the two active robots with the largest h, else 0."""
    ranked = np.where(active, h, -np.inf)
    if ranked.shape[-1] < 2:
        return np.where(active, floor_share, 0.0)
    top2 = np.argpartition(-ranked, 1, axis=-1)[..., :2]
    lower = np.zeros_like(h)
    np.put_along_axis(lower, top2, floor_share, axis=-1)
    return np.where(active, lower, 0.0)


def update_alpha(
    alpha: FloatArray,
    h: FloatArray,
    active: BoolArray,
    beta: float,
    dt: float | FloatArray,
    floor_share: float,
) -> FloatArray:
    """One Euler step of eq. 10 (gamma-only sums), then the projection described above.

    Args:
        alpha: current coefficients ``(B, M, N)``.
        h: eq. 6 barrier values at the new state ``(B, M, N)``.
        active: robots that can still serve each pending task ``(B, M, N)``.
        beta, dt: protocol gain and time step (a float, or ``(B, 1, 1)`` per environment).
        floor_share: 0 for the ``paper`` protocol, the hand-over floor otherwise.
    """
    weight = alpha * h
    gamma = (alpha > 0.0) & (alpha < 1.0) & active
    n_gamma = np.sum(gamma, axis=-1, keepdims=True)
    w_sum = np.sum(np.where(gamma, weight, 0.0), axis=-1, keepdims=True)
    rate = beta * np.where(gamma, n_gamma * weight - w_sum, 0.0)
    lower = handover_floor(h, active, floor_share) if floor_share > 0.0 else np.zeros_like(h)
    return project_simplex(alpha + dt * rate, active, lower)
