"""The task-deadline world: static parameters, batched state, and the event rules (SPEC 1, 8).

:class:`World` holds a scenario's constants as arrays; :class:`WorldState` is the batched,
immutable state. A single environment is the batch of one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..config import Scenario
from ..types import BoolArray, FloatArray, IntArray
from .barriers import deadline_barrier
from .splitting import init_alpha

__all__ = [
    "Events",
    "World",
    "WorldState",
    "detect_events",
    "early_warning",
    "initial_state",
    "select_envs",
    "serving",
]


def _arr(values: list[tuple[float, float]] | list[float], shape: tuple[int, ...]) -> FloatArray:
    return np.asarray(values, dtype=np.float64).reshape(shape)


@dataclass(frozen=True, slots=True, eq=False)
class World:
    """A scenario as arrays (N robots, M tasks, K obstacles, T targets)."""

    scenario: Scenario
    x0: FloatArray  # (N, 2) initial positions
    radius: FloatArray  # (N,)
    v_max: FloatArray  # (N,)
    task_center: FloatArray  # (M, 2)
    task_radius: FloatArray  # (M,)
    deadline: FloatArray  # (M,)
    obstacle_center: FloatArray  # (K, 2)
    obstacle_radius: FloatArray  # (K,)
    targets: FloatArray  # (T, 2)
    fail_at: FloatArray  # (N,) scheduled failure times (s), inf = never

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> World:
        """Build the arrays of a validated scenario."""
        s = scenario
        fail_at = np.full(len(s.robots), np.inf)
        for failure in s.failures:
            fail_at[failure.robot] = failure.at
        return cls(
            scenario=s,
            x0=_arr([r.position for r in s.robots], (-1, 2)),
            radius=_arr([r.radius for r in s.robots], (-1,)),
            v_max=_arr([r.v_max for r in s.robots], (-1,)),
            task_center=_arr([t.center for t in s.tasks], (-1, 2)),
            task_radius=_arr([t.radius for t in s.tasks], (-1,)),
            deadline=_arr([t.deadline for t in s.tasks], (-1,)),
            obstacle_center=_arr([o.center for o in s.obstacles], (-1, 2)),
            obstacle_radius=_arr([o.radius for o in s.obstacles], (-1,)),
            targets=_arr([t.position for t in s.targets], (-1, 2)),
            fail_at=fail_at,
        )

    @property
    def n_robots(self) -> int:
        """N."""
        return int(self.radius.shape[0])

    @property
    def n_tasks(self) -> int:
        """M."""
        return int(self.deadline.shape[0])

    @property
    def dt(self) -> float:
        """Integration step (s)."""
        return self.scenario.dt

    def deadline_h(self, x: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Eq. 6 at positions ``(B, N, 2)`` and times ``(B,)``: h ``(B, M, N)`` and n."""
        h, n, _ = deadline_barrier(
            x, t, self.task_center, self.task_radius, self.deadline, self.v_max
        )
        return h, n


@dataclass(frozen=True, slots=True, eq=False)
class WorldState:
    """Batched world state (B environments).

    Attributes:
        k: step counter ``(B,)``; time is ``k * dt`` (exact multiples, no drift).
        x: positions ``(B, N, 2)``; alpha: splitting coefficients ``(B, M, N)``.
        satisfied, missed: task outcomes ``(B, M)``; satisfied_at (s, NaN while pending) and
        satisfied_by (robot, -1 while pending) ``(B, M)``; detected: targets found ``(B, T)``.
        failed: robots that have failed ``(B, N)`` (docs/model.md §9.1): they never move again,
        hold no share and never satisfy a task; fail_at: their failure times ``(B, N)`` (s, inf
        = never), scheduled or drawn at reset; a robot is failed from the first step with
        t >= fail_at.
        held: shares of robots that can no longer serve and had no serving neighbour to hand
        them to ``(B, M, N)``; always 0 without limited communication (docs/model.md §9.2).
        link_seed: seed of the link dropout draws ``(B,)``.
    """

    k: IntArray
    x: FloatArray
    alpha: FloatArray
    satisfied: BoolArray
    satisfied_at: FloatArray
    satisfied_by: IntArray
    missed: BoolArray
    detected: BoolArray
    failed: BoolArray
    fail_at: FloatArray
    held: FloatArray
    link_seed: IntArray

    def time(self, dt: float) -> FloatArray:
        """Current time of every environment ``(B,)``."""
        return np.asarray(self.k * dt, dtype=np.float64)

    @property
    def pending(self) -> BoolArray:
        """Tasks neither satisfied nor missed ``(B, M)``."""
        return ~(self.satisfied | self.missed)

    @property
    def finished(self) -> BoolArray:
        """Nothing left to do: every task resolved and every target detected ``(B,)``."""
        return np.all(~self.pending, axis=-1) & np.all(self.detected, axis=-1)


def initial_state(
    world: World,
    x: FloatArray,
    fail_at: FloatArray | None = None,
    link_seed: IntArray | int = 0,
) -> WorldState:
    """State at t = 0 for positions ``(B, N, 2)``; alpha by eq. 11 over the robots not failed.

    Args:
        world, x: the world and the start positions.
        fail_at: failure times ``(B, N)`` or ``(N,)`` (s, inf = never); the scenario's
            ``[[failures]]`` by default. Combine them with random ones by ``np.minimum``.
        link_seed: seed of the link dropout draws, ``(B,)`` or one for all.
    """
    batch = x.shape[0]
    h, _ = world.deadline_h(x, np.zeros(batch))
    m, t = world.n_tasks, world.targets.shape[0]
    times = np.broadcast_to(world.fail_at if fail_at is None else fail_at, (batch, world.n_robots))
    failed = times <= 0.0
    return WorldState(
        k=np.zeros(batch, dtype=np.int64),
        x=np.array(x, dtype=np.float64),
        alpha=init_alpha(np.where(failed[:, None, :], -np.inf, h)),
        satisfied=np.zeros((batch, m), dtype=bool),
        satisfied_at=np.full((batch, m), np.nan),
        satisfied_by=np.full((batch, m), -1, dtype=np.int64),
        missed=np.zeros((batch, m), dtype=bool),
        detected=_detections(world, x, np.zeros((batch, t), dtype=bool)),
        failed=failed,
        fail_at=np.array(times, dtype=np.float64),
        held=np.zeros((batch, m, world.n_robots)),
        link_seed=np.array(np.broadcast_to(link_seed, (batch,)), dtype=np.int64),
    )


def _detections(world: World, x: FloatArray, detected: BoolArray) -> BoolArray:
    diff = x[:, :, None, :] - world.targets[None, None, :, :]
    near = np.sum(diff * diff, axis=-1) <= world.scenario.sensing.detection_radius**2
    return detected | np.any(near, axis=1)


@dataclass(frozen=True, slots=True, eq=False)
class Events:
    """What happened in one step (SPEC 8), batched.

    Attributes:
        satisfied, missed: tasks satisfied or missed this step ``(B, M)``.
        warning: pending tasks no robot can still make, even at full speed ``(B, M)``.
        robot_collision, obstacle_collision: robots in contact ``(B, N)``.
        robot_clearance, obstacle_clearance: smallest surface gap ``(B,)`` (inf if none).
        connectivity_lost: robots outside the connectivity disc ``(B, N)``.
        detected: targets detected this step ``(B, T)``.
        h: eq. 6 barrier values at the new state, without margin ``(B, M, N)``.
        failed: robots that failed this step ``(B, N)`` (docs/model.md §9.1).
    """

    satisfied: BoolArray
    missed: BoolArray
    warning: BoolArray
    robot_collision: BoolArray
    obstacle_collision: BoolArray
    robot_clearance: FloatArray
    obstacle_clearance: FloatArray
    connectivity_lost: BoolArray
    detected: BoolArray
    h: FloatArray
    failed: BoolArray


def early_warning(pending: BoolArray, h: FloatArray, failed: BoolArray | None = None) -> BoolArray:
    """Pending tasks that no live robot can still reach in time, even at full speed ``(B, M)``.

    ``failed`` ``(B, N)``: robots that cannot serve whatever their h (none by default).
    """
    live = h if failed is None else np.where(failed[:, None, :], -np.inf, h)
    return pending & (np.max(live, axis=-1) < 0.0)


def serving(state: WorldState, h: FloatArray) -> BoolArray:
    """Robots that can still serve each task ``(B, M, N)``: pending, h >= 0 and not failed."""
    return state.pending[:, :, None] & (h >= 0.0) & ~state.failed[:, None, :]


def _clearances(world: World, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Robot-robot gaps ``(B, N, N)`` (inf on the diagonal) and robot-obstacle gaps ``(B, N, K)``."""
    d_rr = np.sqrt(np.sum((x[:, :, None, :] - x[:, None, :, :]) ** 2, axis=-1))
    gap_rr = d_rr - (world.radius[:, None] + world.radius[None, :])
    n = world.n_robots
    gap_rr = np.where(np.eye(n, dtype=bool), np.inf, gap_rr)
    d_ro = np.sqrt(np.sum((x[:, :, None, :] - world.obstacle_center) ** 2, axis=-1))
    gap_ro = d_ro - (world.radius[:, None] + world.obstacle_radius)
    return gap_rr, gap_ro


def detect_events(world: World, state: WorldState, x_new: FloatArray) -> tuple[WorldState, Events]:
    """Apply the outcome rules at the new positions (time advanced by one step).

    A task is satisfied at the first step at which a robot's centre is strictly inside its disc
    and t <= t_m (ties go to the lowest robot index); it is missed once t > t_m unsatisfied.
    Satisfied and missed tasks drop their coefficients. A robot fails at the first step with
    t >= its failure time; a failed robot never satisfies a task, not even at the step it fails.
    """
    k = state.k + 1
    t = np.asarray(k * world.dt, dtype=np.float64)
    h, _ = world.deadline_h(x_new, t)
    failed = state.failed | (state.fail_at <= t[:, None])
    dist = np.sqrt(np.sum((x_new[:, None, :, :] - world.task_center[None, :, None, :]) ** 2, -1))
    inside = (dist < world.task_radius[None, :, None]) & ~failed[:, None, :]
    in_time = t[:, None] <= world.deadline[None, :]
    new_sat = state.pending & np.any(inside, axis=-1) & in_time
    new_miss = state.pending & ~new_sat & ~in_time
    satisfied = state.satisfied | new_sat
    missed = state.missed | new_miss
    by = np.where(new_sat, np.argmax(inside, axis=-1), state.satisfied_by)
    at = np.where(new_sat, t[:, None], state.satisfied_at)
    pending = ~(satisfied | missed)
    warning = early_warning(pending, h, failed)
    gap_rr, gap_ro = _clearances(world, x_new)
    conn = world.scenario.connectivity
    lost = np.zeros(x_new.shape[:2], dtype=bool)
    if conn is not None:
        lost = np.sum((x_new - np.asarray(conn.center)) ** 2, axis=-1) > conn.radius**2
    detected = _detections(world, x_new, state.detected)
    events = Events(
        satisfied=new_sat,
        missed=new_miss,
        warning=warning,
        robot_collision=np.any(gap_rr < 0.0, axis=-1),
        obstacle_collision=np.any(gap_ro < 0.0, axis=-1),
        robot_clearance=np.min(gap_rr, axis=(1, 2), initial=np.inf),
        obstacle_clearance=np.min(gap_ro, axis=(1, 2), initial=np.inf),
        connectivity_lost=lost,
        detected=detected & ~state.detected,
        h=h,
        failed=failed & ~state.failed,
    )
    new_state = replace(
        state,
        k=k,
        x=x_new,
        satisfied=satisfied,
        missed=missed,
        satisfied_by=by.astype(np.int64),
        satisfied_at=at,
        detected=detected,
        failed=failed,
    )
    return new_state, events


def select_envs(mask: BoolArray, new: WorldState, old: WorldState) -> WorldState:
    """Per environment, ``new`` where ``mask`` ``(B,)`` is set and ``old`` elsewhere."""

    def pick(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.where(mask.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return WorldState(**{f: pick(getattr(new, f), getattr(old, f)) for f in WorldState.__slots__})
