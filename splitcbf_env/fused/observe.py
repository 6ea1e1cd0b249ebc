"""Observations, rewards and the coverage gradient of one copy, compiled (the numpy path's numbers).

Each kernel reads the state after the step (or after a reset) and writes row ``e`` of one output
of :class:`~splitcbf_env.fused.layout.Step`:

- :func:`observe_copy`: ``obs[e]``, the layout of :mod:`splitcbf_env.core.observations` (its
  module docstring), bitwise equal to :func:`~splitcbf_env.core.observations.observe`;
- :func:`reward_copy`: ``reward[e]``, :func:`~splitcbf_env.core.rewards.rewards` for this step's
  events (docs/model.md §8);
- :func:`coverage_copy`: ``coverage_grad[e]``, dH/dx of eq. 13's coverage term
  (:func:`~splitcbf_env.core.nominal.coverage_gradient`, docs/model.md §5).

Every quantity is computed in the numpy path's operation order (sums in index order, numpy's
pairwise summation where numpy uses it, stable ordering of equal distances: lower index first).
The one libm difference is ``exp`` in the coverage kernel (last-bit differences from numpy's).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..types import FloatArray, IntArray
from .layout import Consts, State, Step

__all__ = ["coverage_copy", "observe_copy", "pairwise_sum", "reward_copy"]

_BLOCK = 128  # numpy's PW_BLOCKSIZE


@njit(cache=True, nogil=True)
def _block_sum(a: FloatArray, start: int, n: int) -> float:
    """numpy's sum of one run of at most 128 float64: in order below 8, else in 8 lanes."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[start + i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = start + 8
    end = start + n - n % 8
    while i < end:
        r0, r1, r2, r3 = r0 + a[i], r1 + a[i + 1], r2 + a[i + 2], r3 + a[i + 3]
        r4, r5, r6, r7 = r4 + a[i + 4], r5 + a[i + 5], r6 + a[i + 6], r7 + a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < start + n:
        res += a[i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def pairwise_sum(a: FloatArray, start: int, n: int) -> float:
    """``np.sum(a[start:start + n])`` as numpy adds a contiguous float64 run, bit for bit.

    numpy splits a run longer than 128 into halves (the first a multiple of 8) and adds the two
    sums; this walks the same tree with explicit stacks (numba caches no recursive function).
    """
    if n <= _BLOCK:
        return _block_sum(a, start, n)
    runs = np.empty((128, 3), dtype=np.int64)  # (start, length, halves done): depth <= 63
    sums = np.empty(128)
    runs[0, 0], runs[0, 1], runs[0, 2] = start, n, 0
    top, done = 1, 0
    while top > 0:
        top -= 1
        lo, size, ready = runs[top, 0], runs[top, 1], runs[top, 2]
        if size <= _BLOCK:
            sums[done] = _block_sum(a, lo, size)
            done += 1
        elif ready:
            done -= 1
            sums[done - 1] = sums[done - 1] + sums[done]
        else:
            half = size // 2
            half -= half % 8
            runs[top, 2] = 1
            runs[top + 1, 0], runs[top + 1, 1], runs[top + 1, 2] = lo + half, size - half, 0
            runs[top + 2, 0], runs[top + 2, 1], runs[top + 2, 2] = lo, half, 0
            top += 3
    return sums[0]


@njit(cache=True, nogil=True)
def _put(obs: np.ndarray, i: int, col: int, value: float) -> int:
    """Write ``value`` clipped to [-1, 1] (NaN stays NaN) as float32 at ``obs[i, col]``.

    Returns the next column.
    """
    if value > 1.0:
        value = 1.0
    elif value < -1.0:
        value = -1.0
    obs[i, col] = np.float32(value)
    return col + 1


@njit(cache=True, nogil=True)
def _keep(best_d: FloatArray, best_j: IntArray, count: int, d: float, j: int) -> int:
    """Insert entry ``j`` at distance ``d`` into the ``count`` sorted nearest; the new count.

    The list keeps the ``len(best_d)`` (>= 1) smallest distances, ties in index order (entries
    arrive by increasing index), as a stable argsort orders them.
    """
    k = best_d.shape[0]
    if count == k:
        if not d < best_d[k - 1]:
            return count
        pos = k - 1
    else:
        pos = count
        count += 1
    while pos > 0 and best_d[pos - 1] > d:
        best_d[pos] = best_d[pos - 1]
        best_j[pos] = best_j[pos - 1]
        pos -= 1
    best_d[pos] = d
    best_j[pos] = j
    return count


@njit(cache=True, nogil=True)
def _pad(obs: np.ndarray, i: int, col: int, count: int, slots: int, width: int) -> int:
    """Zero the ``slots - count`` unused slots of ``width`` entries from ``col``; the next column."""
    for _ in range((slots - count) * width):
        obs[i, col] = np.float32(0.0)
        col += 1
    return col


@njit(cache=True, nogil=True)
def _own(
    x: FloatArray,
    u: FloatArray,
    v_max: FloatArray,
    centre: FloatArray,
    scale: float,
    left: float,
    obs: np.ndarray,
) -> int:
    """Columns 0:5 of every robot: (x - c0) / L, u / v_max and the time left; the next column."""
    for i in range(x.shape[0]):
        col = _put(obs, i, 0, (x[i, 0] - centre[0]) / scale)
        col = _put(obs, i, col, (x[i, 1] - centre[1]) / scale)
        col = _put(obs, i, col, u[i, 0] / v_max[i])
        col = _put(obs, i, col, u[i, 1] / v_max[i])
        col = _put(obs, i, col, left)
    return 5


@njit(cache=True, nogil=True)
def _tasks(
    x: FloatArray,
    task_center: FloatArray,
    deadline: FloatArray,
    h: FloatArray,
    alpha: FloatArray,
    satisfied: np.ndarray,
    warning: np.ndarray,
    scale: float,
    obs: np.ndarray,
    start: int,
) -> int:
    """Per task (c_m - x) / L, h / t_m, alpha, satisfied, warning; the next column."""
    m_tasks = deadline.shape[0]
    for i in range(x.shape[0]):
        col = start
        for m in range(m_tasks):
            col = _put(obs, i, col, (task_center[m, 0] - x[i, 0]) / scale)
            col = _put(obs, i, col, (task_center[m, 1] - x[i, 1]) / scale)
            col = _put(obs, i, col, h[m, i] / deadline[m])
            col = _put(obs, i, col, alpha[m, i])
            col = _put(obs, i, col, 1.0 if satisfied[m] else 0.0)
            col = _put(obs, i, col, 1.0 if warning[m] else 0.0)
    return start + 6 * m_tasks


@njit(cache=True, nogil=True)
def _teammates(
    x: FloatArray,
    scale: float,
    slots: int,
    obs: np.ndarray,
    start: int,
    best_d: FloatArray,
    best_j: IntArray,
) -> int:
    """The K nearest teammates at any distance (squared scaled distance, ties to lower index)."""
    if slots == 0:
        return start
    for i in range(x.shape[0]):
        count = 0
        for j in range(x.shape[0]):
            if j != i:
                rx = (x[j, 0] - x[i, 0]) / scale
                ry = (x[j, 1] - x[i, 1]) / scale
                d = rx * rx + ry * ry
                if math.isfinite(d):
                    count = _keep(best_d, best_j, count, d, j)
        col = start
        for q in range(count):
            j = best_j[q]
            col = _put(obs, i, col, (x[j, 0] - x[i, 0]) / scale)
            col = _put(obs, i, col, (x[j, 1] - x[i, 1]) / scale)
            col = _put(obs, i, col, 1.0)
        _pad(obs, i, col, count, slots, 3)
    return start + 3 * slots


@njit(cache=True, nogil=True)
def _obstacles(
    centre: FloatArray,
    velocity: FloatArray,
    radius: FloatArray,
    t: float,
    x: FloatArray,
    scale: float,
    sense: float,
    slots: int,
    obs: np.ndarray,
    start: int,
    best_d: FloatArray,
    best_j: IntArray,
) -> int:
    """The nearest sensed obstacles by surface distance at o(t) = o_0 + v_o t (docs/model.md §9.3).

    ``rel`` holds every obstacle's (o(t) - x) / L for one robot at a time.
    """
    if slots == 0:
        return start
    rel = np.empty((radius.shape[0], 2))
    for i in range(x.shape[0]):
        count = 0
        for k in range(radius.shape[0]):
            rel[k, 0] = (centre[k, 0] + velocity[k, 0] * t - x[i, 0]) / scale
            rel[k, 1] = (centre[k, 1] + velocity[k, 1] * t - x[i, 1]) / scale
            surface = math.sqrt(rel[k, 0] * rel[k, 0] + rel[k, 1] * rel[k, 1]) * scale - radius[k]
            if surface <= sense and math.isfinite(surface):
                count = _keep(best_d, best_j, count, surface, k)
        col = start
        for q in range(count):
            k = best_j[q]
            col = _put(obs, i, col, rel[k, 0])
            col = _put(obs, i, col, rel[k, 1])
            col = _put(obs, i, col, radius[k] / scale)
            col = _put(obs, i, col, 1.0)
        _pad(obs, i, col, count, slots, 4)
    return start + 4 * slots


@njit(cache=True, nogil=True)
def _targets(
    targets: FloatArray,
    detected: np.ndarray,
    x: FloatArray,
    scale: float,
    sense: float,
    slots: int,
    obs: np.ndarray,
    start: int,
    best_d: FloatArray,
    best_j: IntArray,
) -> int:
    """The nearest sensed targets that nobody has detected."""
    if slots == 0:
        return start
    for i in range(x.shape[0]):
        count = 0
        for p in range(targets.shape[0]):
            rx = (targets[p, 0] - x[i, 0]) / scale
            ry = (targets[p, 1] - x[i, 1]) / scale
            dist = math.sqrt(rx * rx + ry * ry) * scale
            if dist <= sense and not detected[p] and math.isfinite(dist):
                count = _keep(best_d, best_j, count, dist, p)
        col = start
        for q in range(count):
            p = best_j[q]
            col = _put(obs, i, col, (targets[p, 0] - x[i, 0]) / scale)
            col = _put(obs, i, col, (targets[p, 1] - x[i, 1]) / scale)
            col = _put(obs, i, col, 1.0)
        _pad(obs, i, col, count, slots, 3)
    return start + 3 * slots


@njit(cache=True, nogil=True)
def observe_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """``out.obs[e]`` ``(N, D)`` float32 at state ``s`` with ``out.u[e]`` as the last velocities.

    The layout of :mod:`splitcbf_env.core.observations` (own state, tasks, teammate, obstacle
    and target slots, padding zeros), clipped to [-1, 1]; the caller zeroes ``out.u[e]`` at a
    reset.
    """
    x, obs, scale = s.x[e], out.obs[e], c.frame_scale
    left = (c.horizon - s.t[e]) / c.horizon
    col = _own(x, out.u[e], c.v_max, c.frame_center, scale, left, obs)
    col = _tasks(
        x,
        c.task_center,
        c.deadline,
        s.h[e],
        s.alpha[e],
        s.satisfied[e],
        s.warning[e],
        scale,
        obs,
        col,
    )
    k = c.teammates
    best_d = np.empty(max(k, c.obstacles, c.targets_slots))  # the nearest found so far
    best_j = np.empty(best_d.shape[0], dtype=np.int64)
    col = _teammates(x, scale, k, obs, col, best_d[:k], best_j[:k])
    k = c.obstacles
    col = _obstacles(
        c.obstacle_center,
        c.obstacle_velocity,
        c.obstacle_radius,
        s.t[e],
        x,
        scale,
        c.sense,
        k,
        obs,
        col,
        best_d[:k],
        best_j[:k],
    )
    k = c.targets_slots
    _targets(c.targets, s.detected[e], x, scale, c.sense, k, obs, col, best_d[:k], best_j[:k])


@njit(cache=True, nogil=True)
def _energy(u: FloatArray, v_max: FloatArray, dt: float, out: FloatArray) -> None:
    """Every robot's energy term |u_i|^2 / v_i^2 * dt into ``out``."""
    for i in range(u.shape[0]):
        out[i] = (u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1]) / (v_max[i] * v_max[i]) * dt


@njit(cache=True, nogil=True)
def _count(flags: np.ndarray) -> int:
    """How many of ``flags`` are set."""
    total = 0
    for q in range(flags.shape[0]):
        total += flags[q]
    return total


@njit(cache=True, nogil=True)
def _own_events(
    x: FloatArray,
    targets: FloatArray,
    detected: np.ndarray,
    reach: float,
    satisfied: np.ndarray,
    satisfied_by: IntArray,
    found: FloatArray,
    solved: FloatArray,
) -> None:
    """Per robot, this step's detections within its detection radius and the tasks it satisfied."""
    for i in range(x.shape[0]):
        total = 0
        for p in range(targets.shape[0]):
            if detected[p]:
                dx, dy = x[i, 0] - targets[p, 0], x[i, 1] - targets[p, 1]
                total += dx * dx + dy * dy <= reach
        found[i] = total
        total = 0
        for m in range(satisfied.shape[0]):
            total += satisfied[m] and satisfied_by[m] == i
        solved[i] = total


@njit(cache=True, nogil=True)
def reward_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """``out.reward[e]`` ``(N,)`` for the step that applied ``out.u[e]`` with its events.

    :mod:`splitcbf_env.core.rewards`: with ``c.r_team`` every robot receives the team's
    detections, tasks and misses less the mean energy; otherwise each robot its own detections
    (within its detection radius) and tasks, less its energy and every miss.
    """
    n = s.x.shape[1]
    energy = np.empty((3, n))
    _energy(out.u[e], c.v_max, c.dt, energy[0])
    missed = float(_count(out.missed[e]))
    reward = out.reward[e]
    if c.r_team:
        gain = c.r_target * _count(out.detected[e]) + c.r_task * _count(out.satisfied[e])
        value = gain - c.r_miss * missed - c.r_energy * (pairwise_sum(energy[0], 0, n) / n)
        reward[:] = value
        return
    found, solved = energy[1], energy[2]
    reach = c.detect * c.detect
    _own_events(
        s.x[e],
        c.targets,
        out.detected[e],
        reach,
        out.satisfied[e],
        s.satisfied_by[e],
        found,
        solved,
    )
    for i in range(n):
        reward[i] = (
            c.r_target * found[i]
            + c.r_task * solved[i]
            - c.r_energy * energy[0, i]
            - c.r_miss * missed
        )


@njit(cache=True, nogil=True)
def coverage_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """``out.coverage_grad[e]`` ``(N, 2)``: dH/dx over the sensed, undetected targets (eq. 13).

    dH/dx = -sum_p w_p (x - p) exp(-|x - p|^2 / (2 sigma^2)) / sigma^2 (docs/model.md §5).
    """
    x, targets, detected, grad = s.x[e], c.targets, s.detected[e], out.coverage_grad[e]
    reach = c.sense * c.sense
    var = c.sigma * c.sigma
    for i in range(x.shape[0]):
        gx, gy = 0.0, 0.0
        for p in range(targets.shape[0]):
            dx, dy = x[i, 0] - targets[p, 0], x[i, 1] - targets[p, 1]
            d2 = dx * dx + dy * dy
            kernel = math.exp(-d2 / (2.0 * var)) if d2 <= reach and not detected[p] else 0.0
            gx += kernel * dx
            gy += kernel * dy
        grad[i, 0] = -gx / var
        grad[i, 1] = -gy / var
