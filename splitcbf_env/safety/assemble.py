"""Assemble the per-robot filter rows from the world state (paper eq. 17, docs/model.md §3-4).

Each barrier's condition h' + kappa(h) >= 0 becomes a row G u <= b in the robot's own velocity:

- obstacle k (sensed: surface within range):  -2 (x - o_k)^T u <= kappa(h_k) - 2 (x - o_k)^T o_k'
- robot j (sensed: surface within range):      -2 (x_i - x_j)^T u <= kappa(h_ij) / 2
  (kappa(h_ij) in full against a failed robot j, which does not move: docs/model.md §9.1)
- connectivity:                                 2 (x - x_0)^T u <= kappa(h_0)
- deadline m (pending, alpha > 0):  (alpha / v) n^T u <= kappa(alpha (h - eps)) - alpha
- input (unicycles): the six rows of the input polygon (docs/dynamics.md), never relaxed

where eps is the deadline margin (docs/model.md §2), alpha is frozen over the step (§3) and o_k(t)
moves at its constant velocity o_k' (docs/model.md §9). For a unicycle, x is its look-ahead
point, the robot and obstacle radii grow by its look-ahead l, the connectivity radius and task
radii shrink by it, and v is the input polygon's inscribed radius (docs/dynamics.md). Sensing is
from the robot's centre. A failed robot has no rows (it does not move).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..core.barriers import (
    class_k,
    connectivity_barrier,
    obstacle_barrier,
    robot_barrier,
    sq_norm,
)
from ..core.unicycle import input_rows
from ..core.world import World, WorldState
from ..types import BoolArray, FloatArray, IntArray
from .problem import FilterProblem, RowKind, compact_rows

__all__ = ["assemble"]


def _block(
    G: FloatArray,
    b: FloatArray,
    valid: BoolArray,
    kind: RowKind,
    *,
    weight: FloatArray | None = None,
    rank: IntArray | None = None,
    index: IntArray | None = None,
) -> tuple[np.ndarray, ...]:
    """Rows of one kind, shaped ``(B, N, R_kind, ...)``, with kind, index, weight and level.

    ``index`` names each row's obstacle, robot or task (by default its slot).
    """
    idx = np.broadcast_to(np.arange(b.shape[-1]), b.shape) if index is None else index
    w = np.ones(b.shape) if weight is None else weight
    level = np.full(b.shape, kind.level) + (0 if rank is None else rank)
    return G, valid, b, np.full(b.shape, kind), idx, w, level


def _near_robot_rows(
    world: World, state: WorldState, p: FloatArray, kappa: Callable[[FloatArray], FloatArray]
) -> tuple[np.ndarray, ...] | None:
    """The robot rows through the grid (valid ones first, by neighbour), or ``None``.

    The same rows as the dense block in the same order, with fewer invalid slots; ``None``
    where the dense path is used (:meth:`~splitcbf_env.core.world.World.near_gaps`).
    """
    sense = world.scenario.sensing.range
    near = world.near_gaps(state.x, sense + float(np.max(world.radius, initial=0.0)))
    if near is None:
        return None
    batch, n = p.shape[:2]
    env, i, j, gap = near
    keep = gap + world.radius[i] <= sense
    env, i, j = env[keep], i[keep], j[keep]
    reach = world.radius + world.lookahead
    diff = p[env, i] - p[env, j]
    h = sq_norm(diff) - (reach[i] + reach[j]) ** 2
    share = np.where(state.failed[env, j], 1.0, 0.5)  # a failed robot takes no half
    group = env * n + i
    slot = np.arange(group.size) - np.searchsorted(group, group)
    width = int(np.max(slot, initial=-1)) + 1
    G = np.zeros((batch, n, width, 2))
    b = np.zeros((batch, n, width))
    valid = np.zeros((batch, n, width), dtype=bool)
    index = np.zeros((batch, n, width), dtype=np.int64)
    G[env, i, slot] = -(2.0 * diff)
    b[env, i, slot] = kappa(h) * share
    valid[env, i, slot] = True
    index[env, i, slot] = j
    return _block(G, b, valid, RowKind.ROBOT, index=index)


def assemble(world: World, state: WorldState, u_ref: FloatArray) -> FilterProblem:
    """Build the batch of projection problems for ``u_ref`` ``(B, N, 2)`` at ``state``."""
    s = world.scenario
    ctrl = s.controller

    def kappa(r: FloatArray) -> FloatArray:
        return class_k(ctrl.class_k, ctrl.gain, r)

    t = state.t
    p = world.control_points(state.x, state.heading)
    batch, n = p.shape[:2]
    sense = s.sensing.range
    reach = world.radius + world.lookahead
    gap_ro = world.obstacle_gaps(state.x, t, world.radius)
    blocks = []
    h_o, grad_o, dh_dt = obstacle_barrier(
        p, reach, world.obstacle_centers(t), world.obstacle_radius, world.obstacle_velocity
    )
    sensed = gap_ro + world.radius[:, None] <= sense
    blocks.append(_block(-grad_o, kappa(h_o) + dh_dt, sensed, RowKind.OBSTACLE))
    robot_rows = _near_robot_rows(world, state, p, kappa)
    if robot_rows is None:
        h_r, grad_r = robot_barrier(p, reach)
        near = world.robot_gaps(state.x, world.radius) + world.radius[:, None] <= sense
        share = np.where(state.failed[:, None, :], 1.0, 0.5)  # a failed robot takes no half
        robot_rows = _block(-grad_r, kappa(h_r) * share, near, RowKind.ROBOT)
    blocks.append(robot_rows)
    if s.connectivity is not None:
        h_c, grad_c = connectivity_barrier(
            p, np.asarray(s.connectivity.center), s.connectivity.radius - world.lookahead
        )
        blocks.append(
            _block(
                -grad_c[:, :, None, :],
                kappa(h_c)[..., None],
                np.ones((batch, n, 1), dtype=bool),
                RowKind.CONNECTIVITY,
            )
        )
    if np.any(world.unicycle):
        G_u, b_u = input_rows(
            state.heading, world.v_max, world.omega_max, world.lookahead, world.dt
        )
        uni = np.broadcast_to(world.unicycle[None, :, None], b_u.shape)
        blocks.append(_block(G_u, b_u, uni, RowKind.INPUT))
    h, unit = world.deadline_at(state)
    alpha = state.alpha
    use = state.pending[:, :, None] & (alpha > 0.0)
    G_d = alpha[..., None] * unit / world.speed[:, None]
    b_d = kappa(alpha * (h - s.deadline_margin - world.dt)) - alpha
    weight = 1.0 / np.where(use, alpha, 1.0)
    key = -alpha + 1e-9 * world.deadline[None, :, None] / np.max(world.deadline)
    rank = np.argsort(np.argsort(key, axis=1, kind="stable"), axis=1, kind="stable")
    blocks.append(
        _block(
            np.swapaxes(G_d, 1, 2),
            np.swapaxes(b_d, 1, 2),
            np.swapaxes(use, 1, 2),
            RowKind.DEADLINE,
            weight=np.swapaxes(weight, 1, 2),
            rank=np.swapaxes(rank, 1, 2),
        )
    )
    G, valid, *cols = (np.concatenate(parts, axis=2) for parts in zip(*blocks, strict=True))
    valid = valid & ~state.failed[:, :, None]
    rows = valid.shape[-1]
    G, valid, (b, kind, index, weight, level) = compact_rows(
        G.reshape(-1, rows, 2),
        valid.reshape(-1, rows),
        *(c.reshape(-1, rows) for c in cols),
        force=n != robot_rows[0].shape[2],  # the grid's robot block: as the dense one compacts
    )
    return FilterProblem(
        u_ref=np.asarray(u_ref, dtype=np.float64).reshape(-1, 2),
        v_max=np.broadcast_to(world.disc, (batch, n)).reshape(-1).copy(),
        G=G,
        b=b,
        valid=valid,
        kind=kind.astype(np.int64),
        index=index.astype(np.int64),
        weight=weight,
        level=level.astype(np.int64),
    )
