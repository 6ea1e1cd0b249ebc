"""Fixed-size per-robot observations, batch-first, shared by the PettingZoo and vectorized envs.

Layout of one robot's vector (float32, every entry clipped to [-1, 1]); L is the world scale
(:func:`world_frame`), positions are relative to the world centre c0:

| slice | content |
|---|---|
| 0:2 | own position (x - c0) / L |
| 2:4 | own velocity applied last step / v_max |
| 4 | time left (horizon - t) / horizon |
| per task (6 each) | task centre - x (/ L), h / deadline, own alpha, satisfied, warning |
| per teammate slot (3 each, K nearest) | relative position / L, present (1) or padding (0) |
| per obstacle slot (4 each, sensed, nearest) | relative centre o(t) - x / L, radius / L, present |
| per target slot (3 each, sensed and not detected, nearest) | relative position / L, present |
| per uncovered-cell slot (3 each, ``coverage_memory`` nearest) | relative cell centre / L, present |

The uncovered-cell slots (docs/model.md §9.5) come from the compiled engine only (:mod:`.fused`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import BoolArray, FloatArray
from .barriers import sq_norm
from .world import World, WorldState

__all__ = ["FIELDS", "ObservationConfig", "ObservationLayout", "observe", "world_frame"]


@dataclass(frozen=True, slots=True)
class ObservationConfig:
    """How many neighbours of each kind a robot observes (padded slots).

    ``coverage_memory``: slots for the nearest cells its coverage grid has not covered yet
    (docs/model.md §9.5); 0 (the default) leaves the observation without them.
    """

    teammates: int = 4
    obstacles: int = 3
    targets: int = 4
    coverage_memory: int = 0

    def __post_init__(self) -> None:
        for name in ("teammates", "obstacles", "targets", "coverage_memory"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"ObservationConfig.{name} must be an int >= 0, got {value!r}")


def world_frame(world: World) -> tuple[FloatArray, float]:
    """World centre c0 and scale L: everything of the scenario lies within L of c0.

    Moving obstacles count at their positions at t = 0 and at the horizon.
    """
    s = world.scenario
    ends = world.obstacle_centers(np.array([0.0, s.horizon]))
    pts = [world.x0, world.task_center, ends, world.targets]
    allp = np.concatenate([p.reshape(-1, 2) for p in pts])
    centre = (
        np.asarray(s.connectivity.center)
        if s.connectivity is not None
        else 0.5 * (allp.min(0) + allp.max(0))
    )
    reach = np.max(np.linalg.norm(allp - centre, axis=-1)) + np.max(world.task_radius)
    if s.connectivity is not None:
        reach = max(reach, s.connectivity.radius)
    return centre, float(reach + s.sensing.range)


FIELDS: dict[str, tuple[str, ...]] = {
    "position": ("x", "y"),
    "velocity": ("vx", "vy"),
    "time_left": ("time_left",),
    "tasks": ("dx", "dy", "h", "alpha", "satisfied", "warning"),
    "teammates": ("dx", "dy", "present"),
    "obstacles": ("dx", "dy", "radius", "present"),
    "targets": ("dx", "dy", "present"),
    "uncovered": ("dx", "dy", "present"),
}
"""Field names of each group of the observation vector, in order (module docstring)."""


@dataclass(frozen=True, slots=True)
class ObservationLayout:
    """Where each group sits in a robot's observation vector, and its entries by field name.

    ``group(obs, "tasks")`` is ``(..., M, 6)``; ``field(obs, "tasks", "satisfied")`` is
    ``(..., M)``: policies read observations by name, not by offset.
    """

    counts: dict[str, int]

    @classmethod
    def of(cls, world: World, cfg: ObservationConfig) -> ObservationLayout:
        """The layout of ``world``'s observations with ``cfg``'s neighbour slots."""
        counts = {"position": 1, "velocity": 1, "time_left": 1, "tasks": world.n_tasks}
        counts |= {"teammates": cfg.teammates, "obstacles": cfg.obstacles, "targets": cfg.targets}
        counts["uncovered"] = cfg.coverage_memory
        return cls(counts)

    @property
    def slices(self) -> dict[str, slice]:
        """The slice of every group."""
        out, start = {}, 0
        for name, fields in FIELDS.items():
            size = self.counts[name] * len(fields)
            out[name] = slice(start, start + size)
            start += size
        return out

    @property
    def size(self) -> int:
        """Length D of one robot's observation."""
        return sum(self.counts[name] * len(fields) for name, fields in FIELDS.items())

    def group(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The entries of group ``name``: ``(..., count, fields)``."""
        part = obs[..., self.slices[name]]
        return part.reshape(*obs.shape[:-1], self.counts[name], len(FIELDS[name]))

    def field(self, obs: np.ndarray, name: str, field: str) -> np.ndarray:
        """One field of group ``name`` for every slot: ``(..., count)``."""
        return self.group(obs, name)[..., FIELDS[name].index(field)]


def _nearest(feat: FloatArray, dist: FloatArray, ok: BoolArray, k: int) -> FloatArray:
    """The k nearest valid entries of ``feat`` ``(B, N, E, F)`` plus a present flag, padded.

    Returns ``(B, N, k * (F + 1))``.
    """
    batch, n, entries, width_f = feat.shape
    if entries == 0 or k == 0:
        return np.zeros((batch, n, k * (width_f + 1)))
    d = np.where(ok, dist, np.inf)
    width = min(k, entries)
    order = np.argsort(d, axis=-1, kind="stable")[..., :width]
    flat = (np.arange(batch * n)[:, None] * entries + order.reshape(batch * n, width)).reshape(-1)
    present = np.isfinite(d.reshape(-1)[flat]).reshape(batch, n, width)
    picked = feat.reshape(-1, width_f)[flat].reshape(batch, n, width, width_f)
    out = np.zeros((batch, n, k, width_f + 1))
    out[:, :, :width, :width_f] = np.where(present[..., None], picked, 0.0)
    out[:, :, :width, width_f] = present
    return out.reshape(batch, n, -1)


def _dense_teammates(x: FloatArray, scale: float, k: int) -> FloatArray:
    """The k nearest teammates of every robot (any distance), ties to the lower index."""
    n = x.shape[1]
    rel_mate = (x[:, None, :, :] - x[:, :, None, :]) / scale  # (B, N, N, 2): j relative to i
    dist_mate = sq_norm(rel_mate)
    return _nearest(rel_mate, dist_mate, ~np.eye(n, dtype=bool)[None], k)


def _teammates(world: World, x: FloatArray, scale: float, k: int) -> FloatArray:
    """:func:`_dense_teammates` through the grid where it pays off, with the same result.

    The teammates within the sensing range plus a radius are sorted as the dense path sorts
    them (distance, then index); a robot whose k-th nearest is not certainly among them is
    computed densely.
    """
    batch, n = x.shape[:2]
    cutoff = world.scenario.sensing.range + float(np.max(world.radius, initial=0.0))
    near = world.near_gaps(x, cutoff) if 0 < k < n else None
    if near is None:
        return _dense_teammates(x, scale, k)
    env, i, j, _ = near
    rel = (x[env, j] - x[env, i]) / scale
    dist = sq_norm(rel)
    group = env * n + i
    order = np.lexsort((j, dist, group))
    group, rel, dist = group[order], rel[order], dist[order]
    slot = np.arange(group.size) - np.searchsorted(group, group)
    take = slot < k
    out = np.zeros((batch * n, k, 3))
    out[group[take], slot[take], :2] = rel[take]
    out[group[take], slot[take], 2] = 1.0
    # a teammate beyond the cutoff is farther than `bound`: the k-th must be strictly closer
    bound = (cutoff / scale) ** 2 * (1.0 - 1e-9)
    sure = np.zeros(batch * n, dtype=bool)
    sure[group[(slot == k - 1) & (dist < bound)]] = True
    unsure = np.flatnonzero(~sure)
    if unsure.size:  # each such robot against every robot of its environment
        e, r = np.divmod(unsure, n)
        rel_all = (x[e] - x[e, r][:, None, :]) / scale  # (U, N, 2)
        ok = np.arange(n)[None, :] != r[:, None]
        rows = _nearest(rel_all[:, None], sq_norm(rel_all)[:, None], ok[:, None], k)
        out[unsure] = rows.reshape(unsure.size, k, 3)
    return out.reshape(batch, n, -1)


def observe(
    world: World,
    state: WorldState,
    u_prev: FloatArray,
    cfg: ObservationConfig,
) -> np.ndarray:
    """Observations ``(B, N, D)`` float32 for the layout in the module docstring.

    Args:
        world, state: the world and its state; u_prev: last applied velocities ``(B, N, 2)``.
        cfg: neighbour slot counts.
    """
    s = world.scenario
    centre, scale = world_frame(world)
    x = state.x
    batch, n = x.shape[:2]
    t = state.t
    parts = [
        (x - centre) / scale,
        u_prev / world.v_max[:, None],
        np.broadcast_to(((s.horizon - t) / s.horizon)[:, None, None], (batch, n, 1)),
    ]
    rel_task = (world.task_center[None, :, None, :] - x[:, None, :, :]) / scale  # (B, M, N, 2)
    per_task = np.concatenate(
        [
            rel_task,
            (state.h / world.deadline[None, :, None])[..., None],
            state.alpha[..., None],
            np.broadcast_to(state.satisfied[:, :, None, None], (batch, world.n_tasks, n, 1)),
            np.broadcast_to(state.warning[:, :, None, None], (batch, world.n_tasks, n, 1)),
        ],
        axis=-1,
    )
    parts.append(np.swapaxes(per_task, 1, 2).reshape(batch, n, -1))
    parts.append(_teammates(world, x, scale, cfg.teammates))
    rel_obs = (world.obstacle_centers(t)[:, None] - x[:, :, None, :]) / scale
    surface = np.sqrt(sq_norm(rel_obs)) * scale - world.obstacle_radius
    radius = np.broadcast_to(world.obstacle_radius / scale, surface.shape)[..., None]
    parts.append(
        _nearest(
            np.concatenate([rel_obs, radius], -1),
            surface,
            surface <= s.sensing.range,
            cfg.obstacles,
        )
    )
    rel_tgt = (world.targets[None, None] - x[:, :, None, :]) / scale
    dist_tgt = np.sqrt(sq_norm(rel_tgt)) * scale
    seen = (dist_tgt <= s.sensing.range) & ~state.detected[:, None]
    parts.append(_nearest(rel_tgt, dist_tgt, seen, cfg.targets))
    out = np.concatenate([np.asarray(p, dtype=np.float64) for p in parts], axis=-1)
    return np.clip(out, -1.0, 1.0, out=out).astype(np.float32)
