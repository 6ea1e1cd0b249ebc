"""Motion, events and the coefficient update of one copy (Algorithm 1's second half).

:func:`advance_copy` (:func:`move_copy` then :func:`update_copy`) computes them for copy e of a
batch; :func:`advance_at` runs :func:`update_copy` at positions, headings,
times and Euler steps a caller gives (a user's own clock). They compute the exact step of single
integrators and unicycles (docs/model.md §1, §9.4), the outcome rules and events (§8, §9.1, §9.3)
and one step of the splitting protocol, global (eq. 9-10, §3) or over the links of the step
(§9.2). Every operation follows the numpy functions' order (the unicycles' ``tan`` and ``atan2``
come from the C library, ``core/libm.py``), except the local protocol's sums over a robot's
links (sequential, :func:`_split_local`). Sums over
robots replicate ``np.sum``'s pairwise summation (:func:`.sums.np_sum`), sums over the
second-to-last axis are sequential, as numpy's are. Pairwise work (contacts, links) runs over
the grid's neighbours (:mod:`.grid`).
"""

from __future__ import annotations

import numpy as np

from ..core.communication import GOLDEN as _GOLDEN
from ..core.communication import MUL1 as _MUL1
from ..core.communication import MUL2 as _MUL2
from ..core.compiled import kernel
from ..core.splitting import SHARE_TOL
from ..types import BoolArray, FloatArray, IntArray
from . import models
from .barriers import deadline_value
from .grid import DENSE_MAX, Near, build, neighbourhood, neighbours, ring
from .layout import Consts, State, Step
from .scalars import clip, maximum, minimum
from .sums import np_sum
from .walls import wall_distance

__all__ = ["advance_at", "advance_copy", "contact_reach", "move_copy", "update_copy"]


@kernel(inline="always", error_model="numpy")
def move_copy(c: Consts, s: State, e: int, out: Step, new: State) -> None:
    """One step of motion (docs/model.md §1, §9.4, §9.8): each robot's model moves it under
    ``out.u_filter[e]`` (:func:`.models.move`): new centres, headings, velocities, applied
    velocities (the control point's mean velocity) and the model's inputs (a unicycle's
    (v, omega), a double integrator's acceleration). A failed robot's velocity is 0: it stays."""
    u_in, x, theta, vel, failed = out.u_filter[e], s.x[e], s.heading[e], s.v[e], s.failed[e]
    x_new, theta_new, u_out, inputs = new.x[e], new.heading[e], out.u[e], out.u_unicycle[e]
    v_new = new.v[e]
    for i in range(x.shape[0]):
        v0, v1 = (0.0, 0.0) if failed[i] else (vel[i, 0], vel[i, 1])
        n0, n1, heading, u0, u1, in0, in1, w0, w1 = models.move(
            c, i, x[i, 0], x[i, 1], theta[i], v0, v1, u_in[i, 0], u_in[i, 1]
        )
        x_new[i, 0], x_new[i, 1], theta_new[i] = n0, n1, heading
        u_out[i, 0], u_out[i, 1], inputs[i, 0], inputs[i, 1] = u0, u1, in0, in1
        v_new[i, 0], v_new[i, 1] = w0, w1


@kernel(inline="always", error_model="numpy")
def _gap(x: FloatArray, radius: FloatArray, i: int, j: int) -> float:
    """The surface gap of robots i and j at centres ``x``: |x_i - x_j| - (r_i + r_j)."""
    d0, d1 = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
    return np.sqrt(d0 * d0 + d1 * d1) - (radius[i] + radius[j])


@kernel(error_model="numpy")
def _robot_clearance(
    x: FloatArray, radius: FloatArray, rmax: float, reach: float, finite: bool
) -> float:
    """The smallest robot-robot surface gap at centres ``x``, exact, when no pair within
    ``reach`` settles it (docs/model.md §8).

    With every position finite, each robot searches the grid's rings until no robot it has not
    seen can be nearer than the smallest gap so far (a robot compares all others past about
    N cells); with a non-finite position (``finite`` false) every pair is compared, so a NaN
    propagates as ``np.min``'s does.
    """
    n = x.shape[0]
    best = np.inf
    if finite and n > DENSE_MAX:
        g, cand = build(x, reach), np.empty(n, dtype=np.int64)
        for i in range(n):
            r, done = 0, False
            while not done and (2 * r + 1) * (2 * r + 1) <= 4 * n:
                found = ring(g, i, r, cand, 0)
                for q in range(found):
                    if cand[q] != i:
                        best = min(best, _gap(x, radius, i, cand[q]))
                unseen = (r - 0.01) * g.cell - (radius[i] + rmax)  # the nearest gap not seen
                done = unseen >= best or r >= g.nx + g.ny
                r += 1
            if not done:
                for j in range(n):
                    if j != i:
                        best = min(best, _gap(x, radius, i, j))
        return best
    for i in range(n):
        for j in range(n):
            if j != i:
                best = minimum(best, _gap(x, radius, i, j))
    return best


@kernel(error_model="numpy")
def contact_reach(c: Consts) -> float:
    """The sensing range plus twice the largest radius: every contact (|x_i - x_j| < r_i + r_j
    <= 2 rmax) and every sensed robot is within it."""
    return c.sense + 2.0 * np.max(c.radius)


@kernel(inline="always", error_model="numpy")
def _events(c: Consts, s: State, e: int, t: float, out: Step, new: State, around: Near) -> None:
    """The outcome rules at the new centres and time t (docs/model.md §8, §9.1, §9.3).

    ``around``: the new centres' neighbours within :func:`contact_reach`.

    Writes h (eq. 6 at the filtered points), failures, satisfied/missed tasks (ties to the lowest
    robot index; a failed robot never satisfies), the early warning, detections, and the events
    of :class:`~splitcbf_env.core.world.Events`: contacts and smallest surface gaps of the bodies
    (robots, obstacles at o(t) and walls, which count as obstacles), robots outside the
    connectivity disc, new failures.
    """
    radius, task_radius, deadline = c.radius, c.task_radius, c.deadline
    n, m = radius.shape[0], deadline.shape[0]
    x, heading, h = new.x[e], new.heading[e], new.h[e]
    p = np.empty((n, 2))  # the filtered points
    for i in range(n):
        p[i, 0], p[i, 1] = models.control_point(c, x, heading, i)
    failed, fail_at, was_failed = new.failed[e], s.fail_at[e], s.failed[e]
    new.k[e], new.t[e], new.link_seed[e] = s.k[e] + 1, t, s.link_seed[e]
    new.targets[e] = s.targets[e]  # a copy's layout carries over (§9.5)
    for i in range(n):
        new.fail_at[e, i] = fail_at[i]
        failed[i] = was_failed[i] or fail_at[i] <= t
    was_sat, was_miss, sat_by, sat_at = (
        s.satisfied[e],
        s.missed[e],
        s.satisfied_by[e],
        s.satisfied_at[e],
    )
    for mm in range(m):
        cx, cy = c.task_center[mm, 0], c.task_center[mm, 1]
        pending = not (was_sat[mm] or was_miss[mm])
        first = -1
        best = -np.inf
        for i in range(n):
            hi = deadline_value(c, mm, i, t, p[i, 0], p[i, 1])[0]
            h[mm, i] = hi
            live = -np.inf if failed[i] else hi
            if not np.isnan(best) and (live > best or np.isnan(live)):  # np.max: NaN propagates
                best = live
            d0, d1 = x[i, 0] - cx, x[i, 1] - cy
            inside = np.sqrt(d0 * d0 + d1 * d1) < task_radius[mm] and not failed[i]
            if inside and first < 0:
                first = i
        in_time = t <= deadline[mm]
        sat = pending and first >= 0 and in_time
        miss = pending and not sat and not in_time
        out.satisfied[e, mm], out.missed[e, mm] = sat, miss
        new.satisfied[e, mm] = was_sat[mm] or sat
        new.missed[e, mm] = was_miss[mm] or miss
        new.satisfied_by[e, mm] = first if sat else sat_by[mm]
        new.satisfied_at[e, mm] = t if sat else sat_at[mm]
        new.warning[e, mm] = pending and not sat and not miss and best < 0.0
    r2 = c.detect * c.detect
    targets, was_detected = s.targets[e], s.detected[e]
    for q in range(targets.shape[0]):
        near = False
        for i in range(n):
            d0, d1 = x[i, 0] - targets[q, 0], x[i, 1] - targets[q, 1]
            near = near or d0 * d0 + d1 * d1 <= r2
        new.detected[e, q] = was_detected[q] or near
        out.detected[e, q] = near and not was_detected[q]
    o_centre, o_velocity, o_radius = c.obstacle_center, c.obstacle_velocity, c.obstacle_radius
    rmax, finite = np.max(radius), True
    for i in range(n):
        finite = finite and np.isfinite(x[i, 0]) and np.isfinite(x[i, 1])
    cutoff, start, nbr = around.reach, around.start, around.nbr  # holds every contact
    gap_robot, gap_obstacle = np.inf, np.inf
    for i in range(n):  # contacts and clearances: one loop over the near pairs
        x0, x1 = x[i, 0], x[i, 1]
        robot, obstacle = False, False
        for q in range(start[i], start[i + 1]):
            gap = _gap(x, radius, i, nbr[q])
            robot = robot or gap < 0.0
            gap_robot = minimum(gap_robot, gap)
        for k in range(o_radius.shape[0]):
            d0 = x0 - (o_centre[k, 0] + o_velocity[k, 0] * t)
            d1 = x1 - (o_centre[k, 1] + o_velocity[k, 1] * t)
            gap = np.sqrt(d0 * d0 + d1 * d1) - (radius[i] + o_radius[k])
            obstacle = obstacle or gap < 0.0
            gap_obstacle = minimum(gap_obstacle, gap)
        for w in range(c.wall_start.shape[0]):  # walls count as obstacles (docs/model.md §9.6)
            gap = wall_distance(c, w, x0, x1) - radius[i]
            obstacle = obstacle or gap < 0.0
            gap_obstacle = minimum(gap_obstacle, gap)
        out.robot_collision[e, i], out.obstacle_collision[e, i] = robot, obstacle
        out.collision[e, i] = robot or obstacle
        d0, d1 = x0 - c.conn_center[0], x1 - c.conn_center[1]
        out.connectivity_lost[e, i] = c.has_conn and d0 * d0 + d1 * d1 > c.conn_radius**2
        out.failed_now[e, i] = failed[i] and not was_failed[i]
    if n > 1 and not (finite and gap_robot < cutoff - 2.0 * rmax):  # a pair farther apart:
        gap_robot = _robot_clearance(x, radius, rmax, cutoff, finite)  # or a non-finite one
    out.robot_clearance[e], out.obstacle_clearance[e] = gap_robot, gap_obstacle


@kernel(error_model="numpy")
def _top_two(h: FloatArray, active: BoolArray, lower: FloatArray, floor_share: float) -> None:
    """The hand-over floor (docs/model.md §3): ``floor_share`` for the two active robots with
    the largest h (ties to the lower index), 0 elsewhere, written into ``lower``."""
    n = h.shape[0]
    for i in range(n):
        lower[i] = 0.0
    if floor_share <= 0.0:  # the paper protocol: no floor
        return
    if n < 2:
        for i in range(n):
            lower[i] = floor_share if active[i] else 0.0
        return
    first, second = -1, -1
    for i in range(n):
        v = h[i] if active[i] else -np.inf
        if first < 0 or v > (h[first] if active[first] else -np.inf):
            first, second = i, first
        elif second < 0 or v > (h[second] if active[second] else -np.inf):
            second = i
    for i in (first, second):
        if active[i]:
            lower[i] = floor_share


@kernel(error_model="numpy")
def _project_simplex(
    v: FloatArray,
    mask: BoolArray,
    lower: FloatArray,
    y: FloatArray,
    srt: FloatArray,
    out: FloatArray,
) -> None:
    """Euclidean projection onto {a >= lower, sum a = 1, a = 0 outside mask} (docs/model.md §3).

    Sort, cumulative sum and threshold as ``core.splitting.project_simplex``; ``y`` and ``srt``
    are scratch.
    """
    n = v.shape[0]
    mass = 1.0 - np_sum(lower)
    anyone = False
    for i in range(n):
        y[i] = v[i] - lower[i] if mask[i] else -np.inf
        srt[i] = y[i]
        anyone = anyone or mask[i]
    srt.sort()  # ascending: srt[n - 1 - q] is the q-th largest
    csum, count = 0.0, 0
    for q in range(n):
        top = srt[n - 1 - q]
        finite = np.isfinite(top)
        csum += top if finite else 0.0
        if finite and top - (csum - mass) / (q + 1) > 0.0:
            count += 1
    count = max(count, 1)
    csum = 0.0
    for q in range(count):  # the cumulative sum again, up to the threshold's entry
        top = srt[n - 1 - q]
        csum += top if np.isfinite(top) else 0.0
    theta = (csum - mass) / count
    for i in range(n):
        out[i] = maximum(y[i] - theta, 0.0) + lower[i] if mask[i] and anyone else 0.0


@kernel(error_model="numpy")
def _split_global(
    alpha_old: FloatArray,
    held_old: FloatArray,
    h: FloatArray,
    failed: BoolArray,
    satisfied: BoolArray,
    missed: BoolArray,
    beta: float,
    dt: float,
    floor_share: float,
    alpha: FloatArray,
    held: FloatArray,
) -> None:
    """Eq. 9-10 with gamma-only sums, the projection with the hand-over floor, residues dropped.

    eq. 9-10 (docs/model.md §3) for one copy: ``(M, N)`` arrays, ``h``,
    ``failed``, ``satisfied`` and ``missed`` of the new state; writes ``alpha`` and ``held``
    (= ``held_old``).
    """
    m, n = h.shape
    active = np.empty(n, np.bool_)
    work = np.empty((6, n))
    weight, buf, lower, y, v, srt = work[0], work[1], work[2], work[3], work[4], work[5]
    for mm in range(m):
        pending = not (satisfied[mm] or missed[mm])
        n_gamma = 0
        for i in range(n):
            hi, a = h[mm, i], alpha_old[mm, i]
            active[i] = pending and hi >= 0.0 and not failed[i]
            weight[i] = a * hi
            gamma = a > SHARE_TOL and a < 1.0 and active[i]
            n_gamma += gamma
            buf[i] = weight[i] if gamma else 0.0
        w_sum = np_sum(buf)
        for i in range(n):
            a = alpha_old[mm, i]
            gamma = a > SHARE_TOL and a < 1.0 and active[i]
            rate = beta * (n_gamma * weight[i] - w_sum if gamma else 0.0)
            v[i] = a + dt * rate
        _top_two(h[mm], active, lower, floor_share)
        _project_simplex(v, active, lower, y, srt, alpha[mm])
        residue = False  # drop_residues: shares in (0, SHARE_TOL] to 0, the row renormalised
        for i in range(n):
            a = alpha[mm, i]
            drop = a > 0.0 and a <= SHARE_TOL
            residue = residue or drop
            buf[i] = 0.0 if drop else a
        if residue:
            total = np_sum(buf)
            for i in range(n):
                alpha[mm, i] = buf[i] / total
        for i in range(n):
            held[mm, i] = held_old[mm, i]


@kernel(error_model="numpy")
def _splitmix(z: np.uint64) -> np.uint64:
    """The splitmix64 finaliser of ``z + golden`` (wrapping uint64 arithmetic)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MUL1
    z = (z ^ (z >> np.uint64(27))) * _MUL2
    return z ^ (z >> np.uint64(31))


@kernel(error_model="numpy")
def _links(
    x: FloatArray, seed: int, k: int, comm_range: float, dropout: float
) -> tuple[IntArray, IntArray]:
    """Who hears whom at centres ``x`` at step k (docs/model.md §9.2), as
    within range, and the pair's counter-based draw (splitmix64
    of seed, step and pair i * N + j, i < j) at least the dropout; symmetric, no self link.

    Returns CSR ``start`` ``(N + 1,)`` and ``nbr``: robot i hears ``nbr[start[i]:start[i + 1]]``
    (ascending). With a range the candidates are the grid's neighbours within it
    (:func:`.grid.neighbours`); without one every pair is a candidate (the dropout alone thins
    the graph).
    """
    n = x.shape[0]
    ranged = comm_range < np.inf
    if ranged:
        near_start, near = neighbours(x, comm_range)
    else:
        near_start = np.arange(n + 1) * (n - 1)
        near = np.empty(n * (n - 1), dtype=np.int64)
        for i in range(n):
            for j in range(n - 1):
                near[i * (n - 1) + j] = j if j < i else j + 1
    r2 = comm_range * comm_range
    base = _splitmix(_splitmix(np.uint64(seed)) ^ np.uint64(k))
    start = np.empty(n + 1, dtype=np.int64)
    nbr = np.empty(near.shape[0], dtype=np.int64)
    top = 0
    for i in range(n):
        start[i] = top
        for q in range(near_start[i], near_start[i + 1]):
            j = near[q]
            d0, d1 = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1]
            up = not ranged or d0 * d0 + d1 * d1 <= r2
            if dropout > 0.0:
                z = _splitmix(base ^ np.uint64(min(i, j) * n + max(i, j)))
                up = up and float(z >> np.uint64(11)) * 2.0**-53 >= dropout
            if up:
                nbr[top] = j
                top += 1
    start[n] = top
    return start, nbr[:top]


@kernel(error_model="numpy")
def _column_sums(start: IntArray, nbr: IntArray, flow: FloatArray, out: FloatArray) -> None:
    """``out[j]``: the sum of ``flow`` over the links (i, j), in robot order i, as numpy's
    ``np.sum(axis=-2)`` of the dense matrix adds them."""
    out.fill(0.0)
    for i in range(start.shape[0] - 1):
        for q in range(start[i], start[i + 1]):
            out[nbr[q]] += flow[q]


@kernel(error_model="numpy")
def _split_local(
    alpha_old: FloatArray,
    held_old: FloatArray,
    h_new: FloatArray,
    failed: BoolArray,
    satisfied: BoolArray,
    missed: BoolArray,
    x: FloatArray,
    seed: int,
    k: int,
    comm_range: float,
    dropout: float,
    beta: float,
    dt: float,
    floor_share: float,
    alpha_new: FloatArray,
    held: FloatArray,
) -> None:
    """The splitting protocol over the links of step k (docs/model.md §9.2), as
    the local protocol of docs/model.md §9.2 (exchange, hand-off, floor) for one copy, then alpha
    and held zeroed for tasks no longer pending.

    Every pass runs over the links (:func:`_links`), so a step costs about N times the robots
    a robot hears. Column sums add in robot order, as numpy's; a robot's sum over its links is
    sequential (numpy's pairwise sum of the dense row rounds differently, by far less than
    eq. 10's switch tolerance ``SHARE_TOL``).
    """
    m, n = h_new.shape
    start, nbr = _links(x, seed, k, comm_range, dropout)
    flow = np.empty(nbr.shape[0])  # one entry per link (i, nbr[q])
    serve, gamma = np.empty(n, np.bool_), np.empty(n, np.bool_)
    work = np.empty((9, n))
    floor, weight, outflow, scale, alpha = work[0], work[1], work[2], work[3], work[4]
    give, each, surplus, col = work[5], work[6], work[7], work[8]
    count = np.empty(n, np.int64)
    rate = dt * beta
    for mm in range(m):
        h = h_new[mm]
        pending = not (satisfied[mm] or missed[mm])
        for i in range(n):
            serve[i] = pending and h[i] >= 0.0 and not failed[i]
        for i in range(n):  # local_floor: rank among the serving robots i hears
            rank = 0
            for q in range(start[i], start[i + 1]):
                j = nbr[q]
                rank += serve[j] and (h[j] > h[i] or (h[j] == h[i] and j < i))
            floor[i] = floor_share if serve[i] and rank < 2 else 0.0
            a = alpha_old[mm, i]
            gamma[i] = a > SHARE_TOL and a < 1.0 and serve[i]
            weight[i] = a * h[i]
        outflow.fill(0.0)
        for i in range(n):  # 1. exchange
            for q in range(start[i], start[i + 1]):
                j = nbr[q]
                flow[q] = rate * (weight[i] - weight[j]) if gamma[i] and gamma[j] else 0.0
                outflow[j] += maximum(flow[q], 0.0)
        for j in range(n):
            spare = maximum(alpha_old[mm, j] - floor[j], 0.0)
            scale[j] = minimum(1.0, spare / outflow[j] if outflow[j] > 0.0 else 1.0)
        for i in range(n):
            total = 0.0
            for q in range(start[i], start[i + 1]):
                f = flow[q]
                flow[q] = f * scale[nbr[q]] if f > 0.0 else f * scale[i]
                total += flow[q]
            alpha[i] = alpha_old[mm, i] + total
        for i in range(n):  # 2. hand-off
            give[i] = 0.0 if serve[i] else alpha[i] + held_old[mm, i]
            takers = 0
            for q in range(start[i], start[i + 1]):
                takers += serve[nbr[q]]
            count[i] = takers
            each[i] = give[i] / takers if takers > 0 else 0.0
        col.fill(0.0)
        for i in range(n):
            for q in range(start[i], start[i + 1]):
                if serve[nbr[q]]:
                    col[nbr[q]] += each[i]
        for i in range(n):
            alpha[i] = (alpha[i] if serve[i] else 0.0) + col[i]
            held[mm, i] = 0.0 if count[i] > 0 else give[i]
        for i in range(n):  # 3. floor requests
            surplus[i] = maximum(alpha[i] - floor[i], 0.0) if serve[i] else 0.0
        for i in range(n):
            deficit = maximum(floor[i] - alpha[i], 0.0)
            total = 0.0
            for q in range(start[i], start[i + 1]):
                flow[q] = surplus[nbr[q]]
                total += flow[q]
            share = minimum(1.0, deficit / total if total > 0.0 else 0.0)
            for q in range(start[i], start[i + 1]):
                flow[q] = flow[q] * share
        _column_sums(start, nbr, flow, col)
        for j in range(n):  # each robot's grant of its surplus, kept in ``scale``
            scale[j] = minimum(1.0, surplus[j] / col[j] if col[j] > 0.0 else 1.0)
        for q in range(nbr.shape[0]):
            flow[q] = flow[q] * scale[nbr[q]]
        _column_sums(start, nbr, flow, col)
        for i in range(n):
            total = 0.0
            for q in range(start[i], start[i + 1]):
                total += flow[q]
            a = clip(alpha[i] + total - col[i], 0.0, 1.0)
            alpha_new[mm, i] = a if pending else 0.0
            if not pending:
                held[mm, i] = 0.0


@kernel(inline="always", error_model="numpy")
def update_copy(c: Consts, s: State, e: int, t: float, dt: float, out: Step, new: State) -> Near:
    """Copy e's events and coefficient update (eq. 9-10) at the new centres and headings; returns
    the new centres' cells and neighbours within :func:`contact_reach` (for the observations).

    Reads the old state ``s`` and ``new.x[e]``, ``new.heading[e]`` (written by the caller); writes
    the other fields of ``new`` at e (k + 1, time ``t``) and the events of ``out`` at e:
    ``satisfied``, ``missed``, ``detected``, ``collision`` (robot or obstacle contact),
    ``robot_collision``, ``obstacle_collision``, ``robot_clearance``, ``obstacle_clearance``,
    ``connectivity_lost`` and ``failed_now``. ``dt`` is eq. 10's Euler step.
    """
    near = neighbourhood(new.x[e], contact_reach(c))
    _events(c, s, e, t, out, new, near)
    alpha_old, held_old, h, failed = s.alpha[e], s.held[e], new.h[e], new.failed[e]
    satisfied, missed, alpha, held = new.satisfied[e], new.missed[e], new.alpha[e], new.held[e]
    if c.has_comm:
        _split_local(
            alpha_old,
            held_old,
            h,
            failed,
            satisfied,
            missed,
            new.x[e],
            new.link_seed[e],
            new.k[e],
            c.comm_range,
            c.dropout,
            c.beta,
            dt,
            c.floor_share,
            alpha,
            held,
        )
    else:
        _split_global(
            alpha_old,
            held_old,
            h,
            failed,
            satisfied,
            missed,
            c.beta,
            dt,
            c.floor_share,
            alpha,
            held,
        )
    return near


@kernel(inline="always", error_model="numpy")
def advance_copy(c: Consts, s: State, e: int, out: Step, new: State) -> Near:
    """Copy e's motion, events and coefficient update: :func:`move_copy`, :func:`update_copy`.

    Reads the old state ``s`` and the filter's velocities ``out.u_filter[e]``; writes every field
    of ``new`` at e, ``out.u``, ``u_unicycle`` and the events of :func:`update_copy` at e. The
    time is t = (k + 1) dt, eq. 10's step the scenario's dt. Returns :func:`update_copy`'s
    neighbourhood of the new centres.
    """
    move_copy(c, s, e, out, new)
    return update_copy(c, s, e, (s.k[e] + 1) * c.dt, c.dt, out, new)


@kernel(error_model="numpy")
def advance_at(
    c: Consts,
    s: State,
    x: FloatArray,
    heading: FloatArray,
    v: FloatArray,
    t: FloatArray,
    dt: FloatArray,
    out: Step,
    new: State,
) -> None:
    """Every copy's events and coefficient update at the caller's centres ``x`` ``(B, N, 2)``,
    headings ``(B, N)``, velocities ``v`` ``(B, N, 2)`` (double integrators; 0 for the others)
    and times ``t`` ``(B,)``, with Euler steps ``dt`` ``(B,)`` for eq. 10 (a user's own clock,
    :class:`~splitcbf_env.filter.SafetyFilter`)."""
    for e in range(x.shape[0]):
        new.x[e] = x[e]
        new.heading[e] = heading[e]
        new.v[e] = v[e]
        new.covered[e] = s.covered[e]  # no sensing step here: the grids carry over (§9.5)
        update_copy(c, s, e, t[e], dt[e], out, new)
