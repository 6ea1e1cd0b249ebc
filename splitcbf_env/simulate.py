"""Run the pure CBF baseline on a scenario and record what `splitcbf simulate` writes.

The baseline is the paper's controller: eq. 13's reference u* with a = dH/dx over sensed
targets, filtered by the QP of eq. 19, for the whole horizon (Algorithm 1 per step).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import Scenario, check_randomize
from .core.nominal import cost_reference, coverage_gradient, coverage_velocity
from .core.observations import ObservationConfig
from .core.rewards import RewardConfig
from .core.starts import random_start
from .core.world import World, WorldState, initial_state
from .errors import UsageError
from .fused.layout import Step
from .safety.backend import FilterBackend
from .safety.problem import FilterStatus, RowKind
from .types import BoolArray, FloatArray

__all__ = ["Recorder", "Trajectory", "baseline_reference", "seconds", "simulate"]


def seconds(value: float) -> float:
    """A time ``k * dt`` rounded to 12 significant digits (14.45, not 14.450000000000001)."""
    return float(f"{value:.12g}")


def baseline_reference(world: World, state: WorldState) -> FloatArray:
    """The pure CBF baseline's reference velocity (eq. 13 with dH/dx), ``(B, N, 2)``."""
    return cost_reference(world, state, coverage_gradient(world, state))


@dataclass
class Trajectory:
    """Recorded arrays of one environment (T steps, N robots, M tasks, K targets).

    ``t`` (T+1,), ``x`` (T+1, N, 2), ``u`` (T, N, 2) with ``x[k+1] = x[k] + dt * u[k]`` for
    single integrators (for a unicycle, ``u`` is its look-ahead point's mean velocity:
    p[k+1] = p[k] + dt * u[k] with p = x + l (cos heading, sin heading)), ``u_nominal`` (T, N, 2)
    the references they were filtered from (eq. 13's u*), ``alpha`` (T+1, M, N), ``h``
    (T+1, M, N) eq. 6 without margin, the task and target outcomes at every recorded state:
    ``satisfied`` and ``missed`` (T+1, M), ``detected`` (T+1, K); ``heading`` (T+1, N) (constant
    for single integrators), ``u_unicycle`` (T, N, 2) the inputs (v, omega) held over each step
    (NaN for other models), ``obstacles`` (T+1, K, 2) obstacle centres (docs/dynamics.md),
    ``failed`` (T+1, N) bools (docs/model.md §9.1); for double integrators (docs/model.md §9.8)
    ``v`` (T+1, N, 2) the velocities and ``a`` (T, N, 2) the accelerations held over each step
    (``u`` is then the mean velocity v + dt a / 2; ``v`` 0 and ``a`` NaN for other models),
    written to ``trajectory.npz`` only for a team with a double integrator.
    """

    t: FloatArray
    x: FloatArray
    u: FloatArray
    alpha: FloatArray
    h: FloatArray
    u_nominal: FloatArray
    satisfied: BoolArray
    missed: BoolArray
    detected: BoolArray
    heading: FloatArray
    u_unicycle: FloatArray
    obstacles: FloatArray
    failed: BoolArray
    v: FloatArray
    a: FloatArray

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by name, as written to ``trajectory.npz`` (``v`` and ``a`` only for a team
        with a double integrator)."""
        skip = () if self.double.any() else ("v", "a")
        return {name: getattr(self, name) for name in self.__dataclass_fields__ if name not in skip}

    @property
    def double(self) -> BoolArray:
        """Which robots are double integrators ``(N,)`` (those with recorded accelerations)."""
        return ~np.all(np.isnan(self.a), axis=(0, 2))

    def failed_at(self) -> list[float | None]:
        """Per robot, the time of the first recorded state in which it is failed (None: never)."""
        return _failure_times(self.t, self.failed)


def _failure_times(t: FloatArray, failed: BoolArray) -> list[float | None]:
    first = np.argmax(failed, axis=0)
    return [float(t[k]) if failed[k, i] else None for i, k in enumerate(first.tolist())]


_STATE_SERIES = ("x", "alpha", "h", "satisfied", "missed", "detected", "heading", "failed", "v")


@dataclass
class Recorder:
    """Accumulates the per-step outputs of environment 0 into a trajectory and counters."""

    world: World
    series: dict[str, list[Any]] = field(
        default_factory=lambda: {name: [] for name in Trajectory.__dataclass_fields__}
    )
    counts: dict[str, Any] = field(default_factory=dict)

    def start(self, state: WorldState) -> None:
        """Record the initial state."""
        self._record(state)
        m = self.world.n_tasks
        self.counts = {
            "robot_collisions": 0,
            "obstacle_collisions": 0,
            "relaxed_steps": 0,
            "qp_failures": 0,
            "connectivity_lost_steps": 0,
            "min_robot_clearance": float("inf"),
            "min_obstacle_clearance": float("inf"),
            "relaxed_by_kind": {kind.label: 0 for kind in RowKind},
            "warning_at": [None] * m,
            "deadline_relaxed_steps": [0] * m,
            "targets_detected": int(np.sum(state.detected[0])),
        }

    def _record(self, state: WorldState) -> None:
        self.series["t"].append(float(state.t[0]))
        for name in _STATE_SERIES:
            self.series[name].append(getattr(state, name)[0].copy())
        self.series["obstacles"].append(self.world.obstacle_centers(state.t[:1])[0])

    def add(self, state: WorldState, out: Step) -> None:
        """Record one step's outputs (the compiled step's, :class:`~splitcbf_env.fused.layout.Step`)
        and new state."""
        c = self.counts
        was_failed = self.series["failed"][-1]  # a failed robot's reference is recorded as 0
        self.series["u_nominal"].append(np.where(was_failed[:, None], 0.0, out.u_ref[0]))
        self.series["u"].append(out.u[0].copy())
        double = (self.world.accel > 0.0)[:, None]  # the model inputs: (v, omega) or a
        self.series["u_unicycle"].append(np.where(double, np.nan, out.u_unicycle[0]))
        self.series["a"].append(np.where(double, out.u_unicycle[0], np.nan))
        self._record(state)
        c["robot_collisions"] += int(np.sum(out.robot_collision[0]))
        c["obstacle_collisions"] += int(np.sum(out.obstacle_collision[0]))
        c["connectivity_lost_steps"] += int(np.any(out.connectivity_lost[0]))
        c["min_robot_clearance"] = min(c["min_robot_clearance"], float(out.robot_clearance[0]))
        c["min_obstacle_clearance"] = min(
            c["min_obstacle_clearance"], float(out.obstacle_clearance[0])
        )
        status = out.status[0]
        c["relaxed_steps"] += int(np.any(status == FilterStatus.RELAXED))
        c["qp_failures"] += int(np.sum(status == FilterStatus.FALLBACK))
        for kind in np.flatnonzero(np.any(out.relaxed[0], axis=0)):
            c["relaxed_by_kind"][RowKind(int(kind)).label] += 1
        for m in np.flatnonzero(np.any(out.deadline_relaxed[0], axis=0)):
            c["deadline_relaxed_steps"][m] += 1
        for m in np.flatnonzero(state.warning[0]):
            if c["warning_at"][m] is None:
                c["warning_at"][m] = self.series["t"][-1]
        c["targets_detected"] += int(np.sum(out.detected[0]))

    def trajectory(self) -> Trajectory:
        """The recorded arrays."""
        return Trajectory(**{name: np.array(values) for name, values in self.series.items()})

    def summary(
        self, state: WorldState, seed: int, backend: str, randomize: float = 0.0
    ) -> dict[str, Any]:
        """The ``summary.json`` content; times are rounded to the step (:func:`seconds`).

        Per task, ``margin_met`` says whether it was satisfied at least ``deadline_margin``
        before its deadline (``None`` while still pending at the horizon) and
        ``deadline_relaxed_steps`` counts the steps in which the filter relaxed its deadline row
        for some robot (docs/model.md §2, §6): only then can the margin be lost.
        """
        s = self.world.scenario
        traj = self.trajectory()
        speeds = np.max(np.linalg.norm(traj.v, axis=-1), axis=0).tolist()
        accels = np.max(np.linalg.norm(np.nan_to_num(traj.a), axis=-1), axis=0).tolist()
        tasks = []
        for m, task in enumerate(s.tasks):
            sat = bool(state.satisfied[0, m])
            missed = bool(state.missed[0, m])
            at = seconds(float(state.satisfied_at[0, m])) if sat else None
            warning = self.counts["warning_at"][m]
            early = at is not None and at <= task.deadline - s.deadline_margin + 1e-9
            tasks.append(
                {
                    "satisfied": sat,
                    "satisfied_at": at,
                    "satisfied_by": int(state.satisfied_by[0, m]) if sat else None,
                    "deadline": task.deadline,
                    "missed": missed,
                    "warning_at": None if warning is None else seconds(warning),
                    "margin_met": early if sat or missed else None,
                    "deadline_relaxed_steps": self.counts["deadline_relaxed_steps"][m],
                }
            )
        per_task = ("warning_at", "deadline_relaxed_steps")
        counts = {k: v for k, v in self.counts.items() if k not in per_task}
        for key in ("min_robot_clearance", "min_obstacle_clearance"):
            if not np.isfinite(counts[key]):
                counts[key] = None  # nothing to collide with (strict JSON has no Infinity)
        return {
            "scenario": s.name,
            "seed": seed,
            "randomize": randomize,
            "backend": backend,
            "dt": s.dt,
            "deadline_margin": s.deadline_margin,
            "steps": len(self.series["u"]),
            "tasks": tasks,
            "robots": [
                {"failed_at": at}
                | ({"max_speed": speeds[i], "max_accel": accels[i]} if traj.double[i] else {})
                for i, at in enumerate(traj.failed_at())
            ],
            **counts,
        }


def simulate(
    scenario: Scenario,
    seed: int = 0,
    backend: FilterBackend | str = "exact",
    x0: FloatArray | None = None,
    progress: Callable[[int], None] | None = None,
    randomize: float = 0.0,
) -> tuple[Trajectory, dict[str, Any]]:
    """Run the pure CBF baseline for the scenario's horizon.

    Args:
        scenario: the scenario.
        seed: seeds the start perturbation of ``randomize`` and the link dropout draws under
            ``[communication]``; recorded in the summary (the baseline itself draws no other
            random numbers, so without either it changes nothing).
        backend: the filter backend or its name.
        x0: initial positions ``(N, 2)``; the scenario's by default.
        progress: called with 1 after every step (a progress bar's ``update``).
        randomize: move every start uniformly within this radius (seeded by ``seed``, never
            overlapping anything), as the env's ``randomize`` option does; 0 keeps the starts.
    """
    randomize = check_randomize(randomize)
    if randomize and x0 is not None:
        raise UsageError("give either x0 or randomize, not both")
    world, backend = World.from_scenario(scenario), FilterBackend.coerce(backend)
    if x0 is None:
        x0 = random_start(world, np.random.default_rng(seed), randomize)
    state = initial_state(world, np.asarray(x0, dtype=np.float64)[None], link_seed=seed)
    rec = Recorder(world)
    rec.start(state)
    from .fused.step import FusedStep  # compiled (or loaded) on first use

    fused = FusedStep(  # the env's step in coverage action mode, as the CBF baseline drives it
        world,
        backend=backend,
        velocity_mode=False,
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )
    v_max = world.v_max[None, :, None]
    grad = fused.observe(state, np.zeros_like(state.x)).coverage_grad
    for _ in range(scenario.steps):
        state, out = fused(state, coverage_velocity(world, grad) / v_max)
        grad = out.coverage_grad
        rec.add(state, out)
        if progress is not None:
            progress(1)
    return rec.trajectory(), rec.summary(state, seed, backend.name, randomize)
