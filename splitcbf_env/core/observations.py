"""Fixed-size per-robot observations, batch-first, shared by the PettingZoo and vectorized envs.

Layout of one robot's vector (float32, every entry clipped to [-1, 1]); L is the world scale
(:func:`world_frame`), positions are relative to the world centre c0:

| slice | content |
|---|---|
| 0:2 | own position (x - c0) / L |
| 2:4 | own velocity / v_max: applied last step (a double integrator's current velocity) |
| 4 | time left (horizon - t) / horizon |
| per task (6 each) | task centre - x (/ L), h / deadline, own alpha, satisfied, warning |
| per teammate slot (3 each, K nearest) | relative position / L, present (1) or padding (0) |
| per obstacle slot (4 each, sensed, nearest) | relative centre o(t) - x / L, radius / L, present |
| per target slot (3 each, sensed and not detected, nearest) | relative position / L, present |
| per lidar ray (1 each, ``lidar_rays``) | distance to the first wall, obstacle or robot / range |
| per uncovered-cell slot (3 each, ``coverage_memory`` nearest) | relative cell centre / L, present |

The uncovered-cell slots (docs/model.md §9.5) come from the compiled engine only (:mod:`.fused`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..types import FloatArray
from .world import World

__all__ = ["FIELDS", "ObservationConfig", "ObservationLayout", "world_frame"]


@dataclass(frozen=True, slots=True)
class ObservationConfig:
    """How many neighbours of each kind a robot observes (padded slots).

    ``coverage_memory``: slots for the nearest cells its coverage grid has not covered yet
    (docs/model.md §9.5); 0 (the default) leaves the observation without them.

    ``lidar_rays``: a range sensor of that many rays (0, the default: none), spread evenly over
    ``lidar_fov`` radians about the robot's heading (the world +x axis for a single integrator),
    each reading the distance from the robot's centre to the first wall, obstacle or other
    robot along it over ``lidar_range`` (1 when nothing is that close; docs/model.md §9.7). An
    alternative to the nearest-object slots: set ``obstacles = teammates = 0`` to drop them.
    """

    teammates: int = 4
    obstacles: int = 3
    targets: int = 4
    coverage_memory: int = 0
    lidar_rays: int = 0
    lidar_range: float = 100.0
    lidar_fov: float = 2.0 * math.pi

    def __post_init__(self) -> None:
        for name in ("teammates", "obstacles", "targets", "coverage_memory", "lidar_rays"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"ObservationConfig.{name} must be an int >= 0, got {value!r}")
        for name, high in (("lidar_range", 1e6), ("lidar_fov", 2.0 * math.pi)):
            value = getattr(self, name)
            number = isinstance(value, int | float) and not isinstance(value, bool)
            if not (number and 0.0 < value <= high):
                raise ValueError(
                    f"ObservationConfig.{name} must be in (0, {high:g}], got {value!r}"
                )


def world_frame(world: World) -> tuple[FloatArray, float]:
    """World centre c0 and scale L: everything of the scenario lies within L of c0.

    Moving obstacles count at their positions at t = 0 and at the horizon, walls by their ends.
    """
    s = world.scenario
    ends = world.obstacle_centers(np.array([0.0, s.horizon]))
    pts = [world.x0, world.task_center, ends, world.targets, world.wall_start, world.wall_end]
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
    "rays": ("range",),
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
        counts |= {"uncovered": cfg.coverage_memory, "rays": cfg.lidar_rays}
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
