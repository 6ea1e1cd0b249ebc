"""Run the pure CBF baseline on a scenario and record what `splitcbf simulate` writes.

The baseline is the paper's controller: eq. 13's reference u* with a = dH/dx over sensed
targets, filtered by the QP of eq. 19, for the whole horizon (Algorithm 1 per step).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import Scenario
from .core.nominal import cost_reference, coverage_gradient
from .core.world import World, WorldState, initial_state
from .engine import Backend, StepOutput, step
from .safety.problem import KIND_NAMES, Status
from .types import BoolArray, FloatArray

__all__ = ["Recorder", "Trajectory", "baseline_reference", "simulate"]


def baseline_reference(world: World, state: WorldState) -> FloatArray:
    """The pure CBF baseline's reference velocity (eq. 13 with dH/dx), ``(B, N, 2)``."""
    return cost_reference(world, state, coverage_gradient(world, state))


@dataclass
class Trajectory:
    """Recorded arrays of one environment (T steps, N robots, M tasks).

    ``t`` (T+1,), ``x`` (T+1, N, 2), ``u`` (T, N, 2) with ``x[k+1] = x[k] + dt * u[k]``,
    ``alpha`` (T+1, M, N), ``h`` (T+1, M, N) eq. 6 without margin, ``failed`` (T+1, N) bools
    (docs/model.md §9.1).
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    alpha: FloatArray
    h: FloatArray
    failed: BoolArray

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by name, as written to ``trajectory.npz``."""
        return {
            "t": self.t,
            "x": self.x,
            "u": self.u,
            "alpha": self.alpha,
            "h": self.h,
            "failed": self.failed,
        }

    def failed_at(self) -> list[float | None]:
        """Per robot, the time of the first recorded state in which it is failed (None: never)."""
        return _failure_times(self.t, self.failed)


def _failure_times(t: FloatArray, failed: BoolArray) -> list[float | None]:
    first = np.argmax(failed, axis=0)
    return [float(t[k]) if failed[k, i] else None for i, k in enumerate(first.tolist())]


@dataclass
class Recorder:
    """Accumulates the per-step outputs of environment 0 into a trajectory and counters."""

    world: World
    t: list[float] = field(default_factory=list)
    x: list[FloatArray] = field(default_factory=list)
    u: list[FloatArray] = field(default_factory=list)
    alpha: list[FloatArray] = field(default_factory=list)
    h: list[FloatArray] = field(default_factory=list)
    failed: list[BoolArray] = field(default_factory=list)
    counts: dict[str, Any] = field(default_factory=dict)

    def start(self, state: WorldState) -> None:
        """Record the initial state."""
        h, _ = self.world.deadline_h(state.x, state.time(self.world.dt))
        self._record(state, h[0])
        m = self.world.n_tasks
        self.counts = {
            "robot_collisions": 0,
            "obstacle_collisions": 0,
            "relaxed_steps": 0,
            "qp_failures": 0,
            "connectivity_lost_steps": 0,
            "min_robot_clearance": float("inf"),
            "min_obstacle_clearance": float("inf"),
            "relaxed_by_kind": dict.fromkeys(KIND_NAMES, 0),
            "warning_at": [None] * m,
            "targets_detected": int(np.sum(state.detected[0])),
        }

    def _record(self, state: WorldState, h: FloatArray) -> None:
        self.t.append(float(state.time(self.world.dt)[0]))
        self.x.append(state.x[0].copy())
        self.alpha.append(state.alpha[0].copy())
        self.h.append(h.copy())
        self.failed.append(state.failed[0].copy())

    def add(self, state: WorldState, out: StepOutput) -> None:
        """Record one step's outputs and new state."""
        n = self.world.n_robots
        c, ev, res = self.counts, out.events, out.result
        self.u.append(out.u[0].copy())
        self._record(state, out.h[0])
        c["robot_collisions"] += int(np.sum(ev.robot_collision[0]))
        c["obstacle_collisions"] += int(np.sum(ev.obstacle_collision[0]))
        c["connectivity_lost_steps"] += int(np.any(ev.connectivity_lost[0]))
        c["min_robot_clearance"] = min(c["min_robot_clearance"], float(ev.robot_clearance[0]))
        c["min_obstacle_clearance"] = min(
            c["min_obstacle_clearance"], float(ev.obstacle_clearance[0])
        )
        status = res.status[:n]
        c["relaxed_steps"] += int(np.any(status == Status.RELAXED))
        c["qp_failures"] += int(np.sum(status == Status.FALLBACK))
        kinds = res.problem.kind[:n][res.relaxed[:n]]
        for kind in set(kinds.tolist()):
            c["relaxed_by_kind"][KIND_NAMES[kind]] += 1
        for m in np.flatnonzero(ev.warning[0]):
            if c["warning_at"][m] is None:
                c["warning_at"][m] = self.t[-1]
        c["targets_detected"] += int(np.sum(ev.detected[0]))

    def trajectory(self) -> Trajectory:
        """The recorded arrays."""
        return Trajectory(
            t=np.array(self.t),
            x=np.array(self.x),
            u=np.array(self.u),
            alpha=np.array(self.alpha),
            h=np.array(self.h),
            failed=np.array(self.failed, dtype=bool).reshape(len(self.t), self.world.n_robots),
        )

    def summary(self, state: WorldState, seed: int, backend: str) -> dict[str, Any]:
        """The ``summary.json`` content."""
        s = self.world.scenario
        tasks = []
        for m, task in enumerate(s.tasks):
            sat = bool(state.satisfied[0, m])
            tasks.append(
                {
                    "satisfied": sat,
                    "satisfied_at": float(state.satisfied_at[0, m]) if sat else None,
                    "satisfied_by": int(state.satisfied_by[0, m]) if sat else None,
                    "deadline": task.deadline,
                    "missed": bool(state.missed[0, m]),
                    "warning_at": self.counts["warning_at"][m],
                }
            )
        counts = {k: v for k, v in self.counts.items() if k != "warning_at"}
        for key in ("min_robot_clearance", "min_obstacle_clearance"):
            if not np.isfinite(counts[key]):
                counts[key] = None  # nothing to collide with (strict JSON has no Infinity)
        return {
            "scenario": s.name,
            "seed": seed,
            "backend": backend,
            "dt": s.dt,
            "steps": len(self.u),
            "tasks": tasks,
            "robots": [
                {"failed_at": at}
                for at in _failure_times(np.array(self.t), np.array(self.failed, dtype=bool))
            ],
            **counts,
        }


def simulate(
    scenario: Scenario,
    seed: int = 0,
    backend: Backend = "exact",
    solver: str = "osqp",
    x0: FloatArray | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[Trajectory, dict[str, Any]]:
    """Run the pure CBF baseline for the scenario's horizon.

    Args:
        scenario: the scenario.
        seed: recorded in the summary and the seed of the link dropout draws under
            ``[communication]`` (the baseline itself draws no other random numbers).
        backend, solver: the filter backend.
        x0: initial positions ``(N, 2)``; the scenario's by default.
        progress: called with 1 after every step (a progress bar's ``update``).
    """
    world = World.from_scenario(scenario)
    state = initial_state(world, (world.x0 if x0 is None else np.asarray(x0))[None], link_seed=seed)
    rec = Recorder(world)
    rec.start(state)
    for _ in range(scenario.steps):
        state, out = step(world, state, baseline_reference(world, state), backend, solver)
        rec.add(state, out)
        if progress is not None:
            progress(1)
    return rec.trajectory(), rec.summary(state, seed, backend)
