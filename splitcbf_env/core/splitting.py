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

Under limited communication (docs/model.md §9.2) :func:`update_alpha_local` replaces the global
projection by exchanges over the links of the step: every transfer is pairwise, so the team's
total share (coefficients plus ``held`` shares) is conserved exactly.
"""

from __future__ import annotations

import numpy as np

from ..types import BoolArray, FloatArray

__all__ = [
    "SHARE_TOL",
    "drop_residues",
    "handover_floor",
    "init_alpha",
    "local_floor",
    "project_simplex",
    "unsaturated",
    "update_alpha",
    "update_alpha_local",
]

SHARE_TOL = 1e-12
"""Shares at or below this are rounding residues and count as 0 (docs/model.md §3)."""


def unsaturated(alpha: FloatArray, can: BoolArray) -> BoolArray:
    """Eq. 10's switch gamma: ``SHARE_TOL < alpha < 1`` for robots that can serve the task."""
    return (alpha > SHARE_TOL) & (alpha < 1.0) & can


def drop_residues(alpha: FloatArray) -> FloatArray:
    """Set shares in ``(0, SHARE_TOL]`` to 0 and renormalise those rows to sum 1 (last axis).

    Rows without such a share are returned unchanged, bit for bit.
    """
    residue = (alpha > 0.0) & (alpha <= SHARE_TOL)
    kept = np.where(residue, 0.0, alpha)
    total = np.sum(kept, axis=-1, keepdims=True)
    rows = np.any(residue, axis=-1, keepdims=True)
    return np.divide(kept, total, out=alpha.copy(), where=rows)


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
    """Lower bounds: ``floor_share`` for the two active robots with the largest h, else 0.

    Ties go to the lower index (as :func:`local_floor` and the fused engine rank them).
    """
    ranked = np.where(active, h, -np.inf)
    if ranked.shape[-1] < 2:
        return np.where(active, floor_share, 0.0)
    top2 = np.argsort(-ranked, axis=-1, kind="stable")[..., :2]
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
    gamma = unsaturated(alpha, active)
    n_gamma = np.sum(gamma, axis=-1, keepdims=True)
    w_sum = np.sum(np.where(gamma, weight, 0.0), axis=-1, keepdims=True)
    rate = beta * np.where(gamma, n_gamma * weight - w_sum, 0.0)
    lower = handover_floor(h, active, floor_share) if floor_share > 0.0 else np.zeros_like(h)
    return drop_residues(project_simplex(alpha + dt * rate, active, lower))


def local_floor(h: FloatArray, serve: BoolArray, link: BoolArray, floor_share: float) -> FloatArray:
    """The hand-over floor as a robot can know it from its neighbours ``(B, M, N)``.

    Robot i keeps ``floor_share`` when it can serve and is one of the two robots with the largest
    h among itself and the serving robots it hears (ties to the lower index); ``link`` is the
    ``(B, N, N)`` communication graph. With every link up this is :func:`handover_floor`'s rule.
    """
    n = h.shape[-1]
    hi, hj = h[..., :, None], h[..., None, :]
    ahead = (hj > hi) | ((hj == hi) & (np.arange(n)[None, :] < np.arange(n)[:, None]))
    rank = np.sum(link[:, None] & serve[..., None, :] & ahead, axis=-1)
    return np.where(serve & (rank < 2), floor_share, 0.0)


def update_alpha_local(
    alpha: FloatArray,
    held: FloatArray,
    h: FloatArray,
    serve: BoolArray,
    link: BoolArray,
    beta: float,
    dt: float | FloatArray,
    floor_share: float,
) -> tuple[FloatArray, FloatArray]:
    """One step of the splitting protocol over the communication graph ``link`` ``(B, N, N)``.

    Robot i uses only its own alpha, h and held share and, for each robot j it hears, j's alpha,
    h, whether j can serve, and the amounts j offers or requests. Three pairwise stages:

    1. Exchange (eq. 10 over the neighbours): each link between two unsaturated serving robots
       moves ``dt beta (W_i - W_j)`` from j to i (W = alpha h); a giver's total outflow is scaled
       down so it keeps its floor (and stays >= 0), which replaces the clipping to [0, 1].
       A share at or below :data:`SHARE_TOL` takes no part (it is saturated) but is kept: the
       renormalisation of :func:`drop_residues` is not a pairwise transfer.
    2. Hand-off: a robot that can no longer serve (h < 0 or failed) gives its coefficient and
       any held share in equal parts to the serving robots it hears; with none in range it holds
       the share (``held``) and hands it on at the first step it hears one.
    3. Floor (``floor_share > 0``): a robot below its :func:`local_floor` requests the deficit
       from the robots it hears, in proportion to their surplus above their own floors; a donor
       asked for more than its surplus scales every request to it down.

    Args:
        alpha, held: coefficients and held shares ``(B, M, N)``.
        h: eq. 6 values at the new state ``(B, M, N)``.
        serve: robots that can still serve each pending task ``(B, M, N)``.
        link: who hears whom ``(B, N, N)``, symmetric.
        beta, dt, floor_share: as in :func:`update_alpha`.

    Returns:
        The new ``alpha`` and ``held``. Tasks with no serving robot keep their shares held; the
        caller zeroes both for tasks no longer pending.
    """
    pair = link[:, None]
    floor = local_floor(h, serve, link, floor_share)
    gamma = unsaturated(alpha, serve)
    weight = alpha * h
    both = pair & gamma[..., :, None] & gamma[..., None, :]
    flow = np.where(both, dt * beta * (weight[..., :, None] - weight[..., None, :]), 0.0)
    out = np.sum(np.maximum(flow, 0.0), axis=-2)
    surplus = np.maximum(alpha - floor, 0.0)
    scale = np.minimum(1.0, np.divide(surplus, out, out=np.ones_like(out), where=out > 0.0))
    flow = np.where(flow > 0.0, flow * scale[..., None, :], flow * scale[..., :, None])
    alpha = alpha + np.sum(flow, axis=-1)  # flow[..., i, j] goes from j to i

    give = np.where(serve, 0.0, alpha + held)
    takers = pair & serve[..., None, :]
    count = np.sum(takers, axis=-1)
    each = np.divide(give, count, out=np.zeros_like(give), where=count > 0)
    alpha = np.where(serve, alpha, 0.0) + np.sum(takers * each[..., :, None], axis=-2)
    held = np.where(count > 0, 0.0, give)

    deficit = np.maximum(floor - alpha, 0.0)
    surplus = np.where(serve, np.maximum(alpha - floor, 0.0), 0.0)
    offered = np.where(pair, surplus[..., None, :], 0.0)
    total = np.sum(offered, axis=-1)
    share = np.minimum(1.0, np.divide(deficit, total, out=np.zeros_like(total), where=total > 0))
    request = offered * share[..., :, None]
    asked = np.sum(request, axis=-2)
    grant = np.minimum(1.0, np.divide(surplus, asked, out=np.ones_like(asked), where=asked > 0))
    moved = request * grant[..., None, :]
    alpha = alpha + np.sum(moved, axis=-1) - np.sum(moved, axis=-2)
    return np.clip(alpha, 0.0, 1.0), held
