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
pairwise summation where numpy uses it, stable ordering of equal distances: lower index first),
so observations and rewards agree bit for bit. The one libm difference is ``exp`` in the
coverage kernel (last-bit differences from numpy's). Squares of Python floats (``r**2``, which
CPython computes with ``pow``) are written ``r * r``; they agree wherever ``pow`` rounds
correctly. The nearest teammates come from each robot's neighbours (the step's
:class:`~splitcbf_env.fused.grid.Near`), or where they are too few, a search of the cells around
it (:mod:`.grid`, :func:`_mates`), so a team's slots cost about N, not N^2.

Each public kernel only unpacks the named tuples and calls one worker with plain arrays: a call
that passes the tuples on, where LLVM does not inline it, pays a reference count for each of
their arrays (measured at about 0.4 us a call).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.compiled import kernel
from ..core.observations import FIELDS
from ..types import FloatArray, IntArray
from .grid import DENSE_MAX, Near, ring
from .layout import Consts, State, Step
from .lidar import rays
from .models import observed_velocity
from .sums import pairwise_sum

__all__ = ["coverage_copy", "observe_copy", "reward_copy"]


@kernel(inline="always", error_model="numpy")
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


@kernel(inline="always", error_model="numpy")
def _keep(best: FloatArray, k: int, count: int, d: float, j: int) -> int:
    """Insert entry ``j`` at distance ``d`` into the ``count`` sorted nearest; the new count.

    ``best`` rows are (distance, index); the list keeps the ``k`` (>= 1) smallest distances,
    ties in index order (in any order of arrival), as a stable argsort orders them.
    """
    if count == k:
        last_d, last_j = best[k - 1, 0], best[k - 1, 1]
        if not (d < last_d or (d == last_d and j < last_j)):
            return count
        pos = k - 1
    else:
        pos = count
        count += 1
    while pos > 0 and (best[pos - 1, 0] > d or (best[pos - 1, 0] == d and best[pos - 1, 1] > j)):
        best[pos, 0], best[pos, 1] = best[pos - 1, 0], best[pos - 1, 1]
        pos -= 1
    best[pos, 0], best[pos, 1] = d, j
    return count


@kernel(inline="always", error_model="numpy")
def _pad(obs: np.ndarray, i: int, col: int, count: int, slots: int, width: int) -> int:
    """Zero the ``slots - count`` unused slots of ``width`` entries from ``col``; the next column."""
    for _ in range((slots - count) * width):
        obs[i, col] = np.float32(0.0)
        col += 1
    return col


@kernel(inline="always", error_model="numpy")
def _own(
    c: Consts,
    x: FloatArray,
    u: FloatArray,
    v: FloatArray,
    left: float,
    obs: np.ndarray,
) -> None:
    """The groups position ((x - c0) / L), velocity (u / v_max, or a double integrator's state
    v / v_max: :func:`.models.observed_velocity`) and time left of every robot, each from its
    first column."""
    centre, scale, v_max, start = c.frame_center, c.frame_scale, c.v_max, c.obs_start
    for i in range(x.shape[0]):
        col = _put(obs, i, start[_POSITION], (x[i, 0] - centre[0]) / scale)
        _put(obs, i, col, (x[i, 1] - centre[1]) / scale)
        wx, wy = observed_velocity(c, i, u[i, 0], u[i, 1], v[i, 0], v[i, 1])
        col = _put(obs, i, start[_VELOCITY], wx / v_max[i])
        _put(obs, i, col, wy / v_max[i])
        _put(obs, i, start[_TIME_LEFT], left)


@kernel(inline="always", error_model="numpy")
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
) -> None:
    """Per task (c_m - x) / L, h / t_m, alpha, satisfied, warning, from column ``start``."""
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


_DIST = 3  # the column of the distance in the scratch rows of the slot entries

_GROUPS = tuple(FIELDS)
_POSITION, _VELOCITY, _TIME_LEFT = (_GROUPS.index(g) for g in ("position", "velocity", "time_left"))
_TASKS, _TEAMMATES = _GROUPS.index("tasks"), _GROUPS.index("teammates")
_OBSTACLES, _TARGETS = _GROUPS.index("obstacles"), _GROUPS.index("targets")
_RAYS = _GROUPS.index("rays")
_UNCOVERED = _GROUPS.index("uncovered")
_W_TEAMMATES, _W_OBSTACLES = len(FIELDS["teammates"]), len(FIELDS["obstacles"])
_W_TARGETS, _W_UNCOVERED = len(FIELDS["targets"]), len(FIELDS["uncovered"])
"""Group indices into ``Consts.obs_start`` and slot widths (features + present flag), from
:data:`~splitcbf_env.core.observations.FIELDS`."""


@kernel(inline="always", error_model="numpy")
def _nearest(
    rows: FloatArray,
    entries: int,
    width: int,
    slots: int,
    obs: np.ndarray,
    i: int,
    start: int,
    best: FloatArray,
) -> None:
    """Robot i's ``slots`` nearest entries from column ``start``: ``width`` features each and a
    present flag, padded.

    ``rows[:entries]`` hold each entry's features and, in column ``_DIST``, its distance (inf
    where the entry is not observable); ``best`` is scratch for ``slots`` (distance, index)
    pairs.
    """
    count = 0
    if slots > 0:
        for j in range(entries):
            if math.isfinite(rows[j, _DIST]):
                count = _keep(best, slots, count, rows[j, _DIST], j)
    col = start
    for q in range(count):
        j = int(best[q, 1])
        for f in range(width):
            col = _put(obs, i, col, rows[j, f])
        col = _put(obs, i, col, 1.0)
    _pad(obs, i, col, count, slots, width + 1)


@kernel(error_model="numpy")
def _mates(
    near: Near,
    x: FloatArray,
    i: int,
    scale: float,
    k: int,
    best: FloatArray,
    cand: IntArray,
) -> int:
    """Robot i's ``k`` (>= 1) nearest teammates at any distance, into ``best``; their count.

    Distances are squared and over L, ties to the lower index (the dense argsort's order).
    Robot i's neighbours within the reach of ``near`` (:func:`.grid.neighbourhood` of ``x``)
    settle it when the k-th of them lies inside the reach by a relative 1e-6 (every robot not
    listed is farther). Otherwise the rings of ``near``'s cells around robot i are
    searched until no robot not yet seen can be nearer than the k-th (exact), or, past about
    N cells or in a team of at most :data:`~splitcbf_env.fused.grid.DENSE_MAX`, every robot
    is compared.
    """
    n = x.shape[0]
    x0, x1 = x[i, 0], x[i, 1]
    if not (math.isfinite(x0) and math.isfinite(x1)):
        return 0  # no teammate is at a finite distance
    g, start, nbr, reach = near
    count = 0
    for q in range(start[i], start[i + 1]):
        j = nbr[q]
        dx, dy = (x[j, 0] - x0) / scale, (x[j, 1] - x1) / scale
        d = dx * dx + dy * dy
        if math.isfinite(d):
            count = _keep(best, k, count, d, j)
    if count == k:
        j = int(best[k - 1, 1])
        ex, ey = x[j, 0] - x0, x[j, 1] - x1
        if ex * ex + ey * ey < reach * reach * (1.0 - 1e-6):
            return count
    r, count = 0, 0
    while n > DENSE_MAX and (2 * r + 1) * (2 * r + 1) <= 4 * n:
        found = ring(g, i, r, cand, 0)
        for q in range(found):
            j = cand[q]
            dx, dy = (x[j, 0] - x0) / scale, (x[j, 1] - x1) / scale
            d = dx * dx + dy * dy
            if j != i and math.isfinite(d):
                count = _keep(best, k, count, d, j)
        seen = (r - 0.01) * g.cell / scale  # every robot not yet seen is farther
        if (count == k and r > 0 and best[k - 1, 0] < seen * seen) or r >= g.nx + g.ny:
            return count
        r += 1
    count = 0
    for j in range(n):
        dx, dy = (x[j, 0] - x0) / scale, (x[j, 1] - x1) / scale
        d = dx * dx + dy * dy
        if j != i and math.isfinite(d):
            count = _keep(best, k, count, d, j)
    return count


@kernel(inline="always", error_model="numpy")
def _teammates(
    x: FloatArray,
    near: Near,
    i: int,
    scale: float,
    k: int,
    obs: np.ndarray,
    start: int,
    best: FloatArray,
    cand: IntArray,
) -> None:
    """Robot i's ``k`` teammate slots from column ``start``: (x_j - x_i) / L and a present flag
    each, padded."""
    count = _mates(near, x, i, scale, k, best, cand) if k > 0 else 0
    col = start
    for q in range(count):
        j = int(best[q, 1])
        col = _put(obs, i, col, (x[j, 0] - x[i, 0]) / scale)
        col = _put(obs, i, col, (x[j, 1] - x[i, 1]) / scale)
        col = _put(obs, i, col, 1.0)
    _pad(obs, i, col, count, k, _W_TEAMMATES)


@kernel(inline="always", error_model="numpy")
def _obstacle_rows(
    centre: FloatArray,
    velocity: FloatArray,
    radius: FloatArray,
    t: float,
    x0: float,
    x1: float,
    scale: float,
    sense: float,
    rows: FloatArray,
) -> None:
    """Obstacles at o(t) = o_0 + v_o t relative to (x0, x1) and their radii, over L, at their
    surface distance where it is within the sensing range (docs/model.md §9.3)."""
    for k in range(radius.shape[0]):
        rows[k, 0] = (centre[k, 0] + velocity[k, 0] * t - x0) / scale
        rows[k, 1] = (centre[k, 1] + velocity[k, 1] * t - x1) / scale
        rows[k, 2] = radius[k] / scale
        surface = math.sqrt(rows[k, 0] * rows[k, 0] + rows[k, 1] * rows[k, 1]) * scale - radius[k]
        rows[k, _DIST] = surface if surface <= sense else np.inf


@kernel(inline="always", error_model="numpy")
def _target_rows(
    targets: FloatArray,
    detected: np.ndarray,
    x0: float,
    x1: float,
    scale: float,
    sense: float,
    rows: FloatArray,
) -> None:
    """Targets relative to (x0, x1), over L, at their distance where sensed and undetected."""
    for p in range(targets.shape[0]):
        rows[p, 0] = (targets[p, 0] - x0) / scale
        rows[p, 1] = (targets[p, 1] - x1) / scale
        dist = math.sqrt(rows[p, 0] * rows[p, 0] + rows[p, 1] * rows[p, 1]) * scale
        rows[p, _DIST] = dist if dist <= sense and not detected[p] else np.inf


@kernel(inline="always", error_model="numpy")
def _observe(
    c: Consts,
    x: FloatArray,
    u: FloatArray,
    v: FloatArray,
    t: float,
    h: FloatArray,
    alpha: FloatArray,
    satisfied: np.ndarray,
    warning: np.ndarray,
    detected: np.ndarray,
    targets: FloatArray,
    heading: FloatArray,
    obs: np.ndarray,
    near: Near,
) -> None:
    """:func:`observe_copy` on one copy's arrays (``c``'s fields read once, not per robot)."""
    scale, sense = c.frame_scale, c.sense
    centre, velocity, radius = c.obstacle_center, c.obstacle_velocity, c.obstacle_radius
    k_mates, k_obstacles, k_targets = c.teammates, c.obstacles, c.targets_slots
    start = c.obs_start
    _own(c, x, u, v, (c.horizon - t) / c.horizon, obs)
    _tasks(x, c.task_center, c.deadline, h, alpha, satisfied, warning, scale, obs, start[_TASKS])
    n, k, p = x.shape[0], radius.shape[0], targets.shape[0]
    rows = np.empty((max(k, p), 4))  # one kind's entries at a time
    best = np.empty((max(k_mates, k_obstacles, k_targets), 2))  # the nearest so far
    cand = np.empty(n, dtype=np.int64)
    for i in range(n):
        x0, x1 = x[i, 0], x[i, 1]
        _teammates(x, near, i, scale, k_mates, obs, start[_TEAMMATES], best, cand)
        if k_obstacles:
            _obstacle_rows(centre, velocity, radius, t, x0, x1, scale, sense, rows)
        _nearest(rows, k, _W_OBSTACLES - 1, k_obstacles, obs, i, start[_OBSTACLES], best)
        if k_targets:
            _target_rows(targets, detected, x0, x1, scale, sense, rows)
        _nearest(rows, p, _W_TARGETS - 1, k_targets, obs, i, start[_TARGETS], best)
    if c.lidar_rays:  # the rays group (fused/lidar.py)
        rays(c, x, heading, t, obs, start[_RAYS])


@kernel(inline="always", error_model="numpy")
def observe_copy(c: Consts, s: State, e: int, out: Step, near: Near) -> None:
    """``out.obs[e]`` ``(N, D)`` float32 at state ``s`` with ``out.u[e]`` as the last velocities.

    The layout of :mod:`splitcbf_env.core.observations` (own state, tasks, teammate, obstacle
    and target slots, padding zeros, lidar rays), clipped to [-1, 1]; the caller zeroes
    ``out.u[e]`` at a reset. ``near``: the robots' cells and neighbours at ``s.x[e]``
    (:func:`.grid.neighbourhood`, any reach).
    """
    _observe(
        c,
        s.x[e],
        out.u[e],
        s.v[e],
        s.t[e],
        s.h[e],
        s.alpha[e],
        s.satisfied[e],
        s.warning[e],
        s.detected[e],
        s.targets[e],
        s.heading[e],
        out.obs[e],
        near,
    )


@kernel(inline="always", error_model="numpy")
def _energy(u: FloatArray, v_max: FloatArray, dt: float, out: FloatArray) -> None:
    """Every robot's energy term |u_i|^2 / v_i^2 * dt into ``out``."""
    for i in range(u.shape[0]):
        out[i] = (u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1]) / (v_max[i] * v_max[i]) * dt


@kernel(inline="always", error_model="numpy")
def _count(flags: np.ndarray) -> int:
    """How many of ``flags`` are set."""
    total = 0
    for q in range(flags.shape[0]):
        total += flags[q]
    return total


_Events = tuple[np.ndarray, np.ndarray, np.ndarray]
"""This step's (detected, satisfied, missed) flags of one copy."""
_Weights = tuple[float, float, float, float]
"""The reward weights (target, task bonus, energy, miss penalty)."""


@kernel(error_model="numpy")
def _team_rewards(events: _Events, weights: _Weights, reward: FloatArray) -> None:
    """The team's detections, tasks and misses less the mean energy, for every robot.

    ``reward`` holds the energies on entry.
    """
    n = reward.shape[0]
    detected, satisfied, missed = events
    w_target, w_task, w_energy, w_miss = weights
    gain = w_target * _count(detected) + w_task * _count(satisfied)
    value = gain - w_miss * float(_count(missed)) - w_energy * (pairwise_sum(reward, 0, n) / n)
    for i in range(n):
        reward[i] = value


@kernel(error_model="numpy")
def _robot_rewards(
    x: FloatArray,
    targets: FloatArray,
    reach: float,
    satisfied_by: IntArray,
    events: _Events,
    weights: _Weights,
    reward: FloatArray,
) -> None:
    """Each robot's detections (within ``reach`` squared) and tasks, less its energy and every miss.

    ``reward`` holds the energies on entry.
    """
    detected, satisfied, missed = events
    w_target, w_task, w_energy, w_miss = weights
    misses = float(_count(missed))
    for i in range(x.shape[0]):
        found = 0
        for p in range(targets.shape[0]):
            if detected[p]:
                dx, dy = x[i, 0] - targets[p, 0], x[i, 1] - targets[p, 1]
                found += dx * dx + dy * dy <= reach
        solved = 0
        for m in range(satisfied.shape[0]):
            solved += satisfied[m] and satisfied_by[m] == i
        reward[i] = w_target * found + w_task * solved - w_energy * reward[i] - w_miss * misses


@kernel(error_model="numpy")
def _rewards(
    team: bool,
    u: FloatArray,
    v_max: FloatArray,
    dt: float,
    robot: tuple[FloatArray, FloatArray, float, IntArray],
    events: _Events,
    weights: _Weights,
    reward: FloatArray,
) -> None:
    """:func:`reward_copy` on one copy's arrays: the energies first, the rewards replace them.

    ``robot`` is what the per-robot mode needs: (x, targets, reach squared, satisfied_by).
    """
    _energy(u, v_max, dt, reward)
    if team:
        _team_rewards(events, weights, reward)
    else:
        x, targets, reach, satisfied_by = robot
        _robot_rewards(x, targets, reach, satisfied_by, events, weights, reward)


@kernel(inline="always", error_model="numpy")
def reward_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """``out.reward[e]`` ``(N,)`` for the step that applied ``out.u[e]`` with its events.

    :mod:`splitcbf_env.core.rewards`: with ``c.r_team`` every robot receives the team's
    detections, tasks and misses less the mean energy; otherwise each robot its own detections
    (within its detection radius) and tasks, less its energy and every miss.
    """
    robot = (s.x[e], s.targets[e], c.detect * c.detect, s.satisfied_by[e])
    events = (out.detected[e], out.satisfied[e], out.missed[e])
    weights = (c.r_target, c.r_task, c.r_energy, c.r_miss)
    _rewards(c.r_team, out.u[e], c.v_max, c.dt, robot, events, weights, out.reward[e])


@kernel(inline="always", error_model="numpy")
def coverage_copy(c: Consts, s: State, e: int, out: Step) -> None:
    """``out.coverage_grad[e]`` ``(N, 2)``: dH/dx over the sensed, undetected targets (eq. 13).

    dH/dx = -sum_p w_p (x - p) exp(-|x - p|^2 / (2 sigma^2)) / sigma^2 (docs/model.md §5).
    """
    x, targets, detected, grad = s.x[e], s.targets[e], s.detected[e], out.coverage_grad[e]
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
