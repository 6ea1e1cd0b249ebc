"""Motion, events and the coefficient update of one copy: the compiled twin of ``move`` + ``advance``.

:func:`advance_copy` computes, for copy e of a batch, what :func:`~splitcbf_env.core.world.move`
and :func:`~splitcbf_env.engine.advance` compute for the whole batch: the exact step of single
integrators and unicycles (docs/model.md §1, §9.4), the outcome rules and events (§8, §9.1, §9.3)
and one step of the splitting protocol, global (eq. 9-10, §3) or over the links of the step
(§9.2). Every operation follows the numpy path's order, so the numbers agree bit for bit except
where numpy's vectorised ``tan`` and ``arctan2`` (unicycles only) differ from libm by an ulp.
Sums over robots replicate ``np.sum``'s pairwise summation (:func:`np_sum`), sums over the
second-to-last axis are sequential, as numpy's are.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..types import BoolArray, FloatArray
from .layout import Consts, State, Step

__all__ = ["advance_copy", "np_sum"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
_EPS = float(np.finfo(np.float64).eps)  # np.sinc's stand-in for 0
_BLOCK = 128  # numpy's pairwise block size


@njit(cache=True, nogil=True)
def _block(a: FloatArray, lo: int, n: int) -> float:
    """numpy's sum of ``a[lo:lo + n]``, n <= 128: sequential below 8 entries, else 8 accumulators."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        b = lo + i
        r0, r1, r2, r3 = r0 + a[b], r1 + a[b + 1], r2 + a[b + 2], r3 + a[b + 3]
        r4, r5, r6, r7 = r4 + a[b + 4], r5 + a[b + 5], r6 + a[b + 6], r7 + a[b + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def _pairwise(a: FloatArray, n: int) -> float:
    """numpy's pairwise sum of ``a[:n]``: blocks of up to 128, halves (multiples of 8) above.

    The recursion of numpy's ``pairwise_sum`` as a loop over an explicit stack (numba's cache
    does not reload self-recursive functions).
    """
    if n <= _BLOCK:
        return _block(a, 0, n)
    depth = 64
    los, ns = np.zeros(depth, np.int64), np.zeros(depth, np.int64)
    left, done = np.zeros(depth), np.zeros(depth, np.bool_)
    top = 0
    ns[0] = n
    while True:
        size = ns[top]
        if size > _BLOCK:  # a fresh node: descend into its left half
            half = size // 2 - (size // 2) % 8
            los[top + 1], ns[top + 1], done[top + 1] = los[top], half, False
            top += 1
            continue
        v = _block(a, los[top], size)
        top -= 1
        while top >= 0 and done[top]:  # both halves summed: left + right
            v = left[top] + v
            top -= 1
        if top < 0:
            return v
        left[top], done[top] = v, True
        half = ns[top] // 2 - (ns[top] // 2) % 8
        los[top + 1], ns[top + 1], done[top + 1] = los[top] + half, ns[top] - half, False
        top += 1


@njit(cache=True, nogil=True)
def np_sum(a: FloatArray) -> float:
    """``np.sum`` of a contiguous 1-D float array, in numpy's order (pairwise from 8 entries)."""
    return 0.0 + _pairwise(a, a.shape[0])


@njit(cache=True, nogil=True)
def _maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates)."""
    return a if a >= b or np.isnan(a) else b


@njit(cache=True, nogil=True)
def _minimum(a: float, b: float) -> float:
    """``np.minimum`` of two floats (NaN propagates)."""
    return a if a <= b or np.isnan(a) else b


@njit(cache=True, nogil=True)
def _clip(a: float, lo: float, hi: float) -> float:
    """``np.clip`` of a float."""
    return _minimum(_maximum(a, lo), hi)


@njit(cache=True, nogil=True)
def _x_over_tan(z: float) -> float:
    """z / tan(z), 1 at z = 0."""
    return 1.0 if z == 0.0 else z / np.tan(z)


@njit(cache=True, nogil=True)
def _sinc(z: float) -> float:
    """``np.sinc``: sin(pi z) / (pi z), with numpy's eps stand-in at 0."""
    y = np.pi * z
    if y == 0.0:
        y = _EPS
    return np.sin(y) / y


@njit(cache=True, nogil=True)
def _move(c: Consts, s: State, e: int, out: Step, new: State) -> None:
    """One step of motion (docs/model.md §1, §9.4): new centres, headings and applied velocities.

    Single integrators: x + dt u. Unicycles: the (v, omega) whose exact arc moves the look-ahead
    point by dt u, clipped to the input bounds, the arc, and the point's mean velocity.
    """
    dt = c.dt
    for i in range(c.radius.shape[0]):
        ux, uy = out.u_filter[e, i, 0], out.u_filter[e, i, 1]
        x0, x1, theta = s.x[e, i, 0], s.x[e, i, 1], s.heading[e, i]
        if not c.unicycle[i]:
            new.x[e, i, 0], new.x[e, i, 1] = x0 + dt * ux, x1 + dt * uy
            new.heading[e, i] = theta
            out.u[e, i, 0], out.u[e, i, 1] = ux, uy
            out.u_unicycle[e, i, 0], out.u_unicycle[e, i, 1] = np.nan, np.nan
            continue
        look, v_max, w_max = c.lookahead[i], c.v_max[i], c.omega_max[i]
        cos, sin = np.cos(theta), np.sin(theta)
        fwd = cos * ux + sin * uy
        left = -sin * ux + cos * uy
        half = np.arctan2(left, 2.0 * look / dt + fwd)
        v = _clip(fwd * _x_over_tan(half) + left * half, -v_max, v_max)
        omega = _clip(2.0 * half / dt, -w_max, w_max)
        arc = 0.5 * omega * dt
        step = v * dt * _sinc(arc / np.pi)
        n0, n1 = x0 + step * np.cos(theta + arc), x1 + step * np.sin(theta + arc)
        turned = theta + omega * dt
        heading = np.arctan2(np.sin(turned), np.cos(turned))
        p0, p1 = x0 + look * cos, x1 + look * sin
        q0, q1 = n0 + look * np.cos(heading), n1 + look * np.sin(heading)
        new.x[e, i, 0], new.x[e, i, 1], new.heading[e, i] = n0, n1, heading
        out.u[e, i, 0], out.u[e, i, 1] = (q0 - p0) / dt, (q1 - p1) / dt
        out.u_unicycle[e, i, 0], out.u_unicycle[e, i, 1] = v, omega


@njit(cache=True, nogil=True)
def _events(c: Consts, s: State, e: int, t: float, out: Step, new: State) -> None:
    """The outcome rules at the new centres and time t (docs/model.md §8, §9.1, §9.3).

    Writes h (eq. 6 at the filtered points), failures, satisfied/missed tasks (ties to the lowest
    robot index; a failed robot never satisfies), the early warning, detections and contacts.
    """
    n, m = c.radius.shape[0], c.deadline.shape[0]
    new.k[e], new.t[e], new.link_seed[e] = s.k[e] + 1, t, s.link_seed[e]
    for i in range(n):
        new.fail_at[e, i] = s.fail_at[e, i]
        new.failed[e, i] = s.failed[e, i] or s.fail_at[e, i] <= t
    for mm in range(m):
        cx, cy = c.task_center[mm, 0], c.task_center[mm, 1]
        pending = not (s.satisfied[e, mm] or s.missed[e, mm])
        first = -1
        best = -np.inf
        for i in range(n):
            x0, x1 = new.x[e, i, 0], new.x[e, i, 1]
            p0, p1 = x0, x1
            if c.any_unicycle:
                p0 = x0 + c.lookahead[i] * np.cos(new.heading[e, i])
                p1 = x1 + c.lookahead[i] * np.sin(new.heading[e, i])
            d0, d1 = p0 - cx, p1 - cy
            reach = c.task_radius[mm] - c.lookahead[i]
            h = (c.deadline[mm] - t) - (np.sqrt(d0 * d0 + d1 * d1) - reach) / c.speed[i]
            new.h[e, mm, i] = h
            live = -np.inf if new.failed[e, i] else h
            if not np.isnan(best) and (live > best or np.isnan(live)):  # np.max: NaN propagates
                best = live
            d0, d1 = x0 - cx, x1 - cy
            inside = np.sqrt(d0 * d0 + d1 * d1) < c.task_radius[mm] and not new.failed[e, i]
            if inside and first < 0:
                first = i
        in_time = t <= c.deadline[mm]
        sat = pending and first >= 0 and in_time
        miss = pending and not sat and not in_time
        out.satisfied[e, mm], out.missed[e, mm] = sat, miss
        new.satisfied[e, mm] = s.satisfied[e, mm] or sat
        new.missed[e, mm] = s.missed[e, mm] or miss
        new.satisfied_by[e, mm] = first if sat else s.satisfied_by[e, mm]
        new.satisfied_at[e, mm] = t if sat else s.satisfied_at[e, mm]
        still = not (new.satisfied[e, mm] or new.missed[e, mm])
        new.warning[e, mm] = still and best < 0.0
    r2 = c.detect * c.detect
    for q in range(c.targets.shape[0]):
        near = False
        for i in range(n):
            d0, d1 = new.x[e, i, 0] - c.targets[q, 0], new.x[e, i, 1] - c.targets[q, 1]
            near = near or d0 * d0 + d1 * d1 <= r2
        new.detected[e, q] = s.detected[e, q] or near
        out.detected[e, q] = near and not s.detected[e, q]
    for i in range(n):
        x0, x1 = new.x[e, i, 0], new.x[e, i, 1]
        hit = False
        for j in range(n):
            if j != i:
                d0, d1 = x0 - new.x[e, j, 0], x1 - new.x[e, j, 1]
                gap = np.sqrt(d0 * d0 + d1 * d1) - (c.radius[i] + c.radius[j])
                hit = hit or gap < 0.0
        for k in range(c.obstacle_radius.shape[0]):
            o0 = c.obstacle_center[k, 0] + c.obstacle_velocity[k, 0] * t
            o1 = c.obstacle_center[k, 1] + c.obstacle_velocity[k, 1] * t
            d0, d1 = x0 - o0, x1 - o1
            gap = np.sqrt(d0 * d0 + d1 * d1) - (c.radius[i] + c.obstacle_radius[k])
            hit = hit or gap < 0.0
        out.collision[e, i] = hit


@njit(cache=True, nogil=True)
def _top_two(h: FloatArray, active: BoolArray, lower: FloatArray, floor_share: float) -> None:
    """The hand-over floor (docs/model.md §3): ``floor_share`` for the two active robots with
    the largest h (ties to the lower index), 0 elsewhere, written into ``lower``."""
    n = h.shape[0]
    lower[:] = 0.0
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


@njit(cache=True, nogil=True)
def _project_simplex(
    v: FloatArray, mask: BoolArray, lower: FloatArray, y: FloatArray, out: FloatArray
) -> None:
    """Euclidean projection onto {a >= lower, sum a = 1, a = 0 outside mask} (docs/model.md §3).

    Sort, cumulative sum and threshold as ``core.splitting.project_simplex``; ``y`` is scratch.
    """
    n = v.shape[0]
    mass = 1.0 - np_sum(lower)
    anyone = False
    for i in range(n):
        y[i] = v[i] - lower[i] if mask[i] else -np.inf
        anyone = anyone or mask[i]
    srt = np.sort(y)[::-1]
    csum, count = 0.0, 0
    for q in range(n):
        finite = np.isfinite(srt[q])
        csum += srt[q] if finite else 0.0
        if finite and srt[q] - (csum - mass) / (q + 1) > 0.0:
            count += 1
    count = max(count, 1)
    csum = 0.0
    for q in range(count):  # the cumulative sum again, up to the threshold's entry
        csum += srt[q] if np.isfinite(srt[q]) else 0.0
    theta = (csum - mass) / count
    for i in range(n):
        out[i] = _maximum(y[i] - theta, 0.0) + lower[i] if mask[i] and anyone else 0.0


@njit(cache=True, nogil=True)
def _update_global(c: Consts, s: State, e: int, new: State) -> None:
    """Eq. 9-10 with gamma-only sums, then the projection with the hand-over floor (§3)."""
    n, m = c.radius.shape[0], c.deadline.shape[0]
    active = np.empty(n, np.bool_)
    weight, buf, lower, y, v = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for mm in range(m):
        pending = not (new.satisfied[e, mm] or new.missed[e, mm])
        n_gamma = 0
        for i in range(n):
            h, a = new.h[e, mm, i], s.alpha[e, mm, i]
            active[i] = pending and h >= 0.0 and not new.failed[e, i]
            weight[i] = a * h
            gamma = a > 0.0 and a < 1.0 and active[i]
            n_gamma += gamma
            buf[i] = weight[i] if gamma else 0.0
        w_sum = np_sum(buf)
        for i in range(n):
            a = s.alpha[e, mm, i]
            gamma = a > 0.0 and a < 1.0 and active[i]
            rate = c.beta * (n_gamma * weight[i] - w_sum if gamma else 0.0)
            v[i] = a + c.dt * rate
        if c.floor_share > 0.0:
            _top_two(new.h[e, mm], active, lower, c.floor_share)
        else:
            lower[:] = 0.0
        _project_simplex(v, active, lower, y, new.alpha[e, mm])
        new.held[e, mm] = s.held[e, mm]


@njit(cache=True, nogil=True)
def _splitmix(z: np.uint64) -> np.uint64:
    """The splitmix64 finaliser of ``z + golden`` (wrapping uint64 arithmetic)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MUL1
    z = (z ^ (z >> np.uint64(27))) * _MUL2
    return z ^ (z >> np.uint64(31))


@njit(cache=True, nogil=True)
def _links(c: Consts, e: int, new: State, link: BoolArray) -> None:
    """Who hears whom at the new state (docs/model.md §9.2), as ``core.communication.links``:
    centres within range and the pair's counter-based draw at least the dropout."""
    n = link.shape[0]
    ranged = c.comm_range < np.inf
    r2 = c.comm_range * c.comm_range
    base = _splitmix(_splitmix(np.uint64(new.link_seed[e])) ^ np.uint64(new.k[e]))
    for i in range(n):
        link[i, i] = False
        for j in range(i + 1, n):
            up = True
            if ranged:
                d0, d1 = new.x[e, i, 0] - new.x[e, j, 0], new.x[e, i, 1] - new.x[e, j, 1]
                up = d0 * d0 + d1 * d1 <= r2
            if c.dropout > 0.0:
                z = _splitmix(base ^ np.uint64(i * n + j))
                up = up and np.float64(z >> np.uint64(11)) * 2.0**-53 >= c.dropout
            link[i, j] = link[j, i] = up


@njit(cache=True, nogil=True)
def _update_local(c: Consts, s: State, e: int, new: State) -> None:
    """The splitting protocol over the links (docs/model.md §9.2), as ``update_alpha_local``:
    exchange, hand-off, floor; then alpha and held zeroed for tasks no longer pending."""
    n, m = c.radius.shape[0], c.deadline.shape[0]
    link = np.empty((n, n), np.bool_)
    _links(c, e, new, link)
    flow = np.empty((n, n))
    serve, gamma = np.empty(n, np.bool_), np.empty(n, np.bool_)
    work = np.empty((9, n))
    floor, weight, outflow, scale, alpha = work[0], work[1], work[2], work[3], work[4]
    give, each, surplus, col = work[5], work[6], work[7], work[8]
    count = np.empty(n, np.int64)
    rate = c.dt * c.beta
    for mm in range(m):
        h = new.h[e, mm]
        pending = not (new.satisfied[e, mm] or new.missed[e, mm])
        for i in range(n):
            serve[i] = pending and h[i] >= 0.0 and not new.failed[e, i]
        for i in range(n):  # local_floor: rank among the serving robots i hears
            rank = 0
            for j in range(n):
                ahead = h[j] > h[i] or (h[j] == h[i] and j < i)
                rank += link[i, j] and serve[j] and ahead
            floor[i] = c.floor_share if serve[i] and rank < 2 else 0.0
            a = s.alpha[e, mm, i]
            gamma[i] = a > 0.0 and a < 1.0 and serve[i]
            weight[i] = a * h[i]
        outflow[:] = 0.0
        for i in range(n):  # 1. exchange
            for j in range(n):
                both = link[i, j] and gamma[i] and gamma[j]
                flow[i, j] = rate * (weight[i] - weight[j]) if both else 0.0
                outflow[j] += _maximum(flow[i, j], 0.0)
        for j in range(n):
            spare = _maximum(s.alpha[e, mm, j] - floor[j], 0.0)
            scale[j] = _minimum(1.0, spare / outflow[j] if outflow[j] > 0.0 else 1.0)
        for i in range(n):
            for j in range(n):
                f = flow[i, j]
                flow[i, j] = f * scale[j] if f > 0.0 else f * scale[i]
            alpha[i] = s.alpha[e, mm, i] + np_sum(flow[i])
        for i in range(n):  # 2. hand-off
            give[i] = 0.0 if serve[i] else alpha[i] + s.held[e, mm, i]
            takers = 0
            for j in range(n):
                takers += link[i, j] and serve[j]
            count[i] = takers
            each[i] = give[i] / takers if takers > 0 else 0.0
        col[:] = 0.0
        for i in range(n):
            for j in range(n):
                col[j] += (1.0 if link[i, j] and serve[j] else 0.0) * each[i]
        for i in range(n):
            alpha[i] = (alpha[i] if serve[i] else 0.0) + col[i]
            new.held[e, mm, i] = 0.0 if count[i] > 0 else give[i]
        for i in range(n):  # 3. floor requests
            surplus[i] = _maximum(alpha[i] - floor[i], 0.0) if serve[i] else 0.0
        for i in range(n):
            deficit = _maximum(floor[i] - alpha[i], 0.0)
            for j in range(n):
                flow[i, j] = surplus[j] if link[i, j] else 0.0
            total = np_sum(flow[i])
            share = _minimum(1.0, deficit / total if total > 0.0 else 0.0)
            for j in range(n):
                flow[i, j] = flow[i, j] * share
        col[:] = 0.0
        for i in range(n):
            for j in range(n):
                col[j] += flow[i, j]
        for j in range(n):
            grant = _minimum(1.0, surplus[j] / col[j] if col[j] > 0.0 else 1.0)
            for i in range(n):
                flow[i, j] = flow[i, j] * grant
        col[:] = 0.0
        for i in range(n):
            for j in range(n):
                col[j] += flow[i, j]
        for i in range(n):
            a = _clip(alpha[i] + np_sum(flow[i]) - col[i], 0.0, 1.0)
            new.alpha[e, mm, i] = a if pending else 0.0
            if not pending:
                new.held[e, mm, i] = 0.0


@njit(cache=True, nogil=True)
def advance_copy(c: Consts, s: State, e: int, out: Step, new: State) -> None:
    """Copy e's motion, events and coefficient update: ``move`` then ``engine.advance``.

    Reads the old state ``s`` and the filter's velocities ``out.u_filter[e]``; writes every field
    of ``new`` at e and ``out.u``, ``u_unicycle``, ``satisfied``, ``missed``, ``detected`` and
    ``collision`` (robot or obstacle contact) at e. The time is t = (k + 1) dt.
    """
    _move(c, s, e, out, new)
    t = (s.k[e] + 1) * c.dt
    _events(c, s, e, t, out, new)
    if c.has_comm:
        _update_local(c, s, e, new)
    else:
        _update_global(c, s, e, new)
