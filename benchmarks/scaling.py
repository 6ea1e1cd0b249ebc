"""Measurement 4: one world step of one env with N robots against a Robotarium-style certificate.

Both sides get the same positions and the same reference velocities (the pure CBF baseline's
eq. 13 reference) at every timed step; ours runs the env's compiled step
(:class:`splitcbf_env.fused.step.FusedStep` in velocity mode: the rows, the filter, integration,
events, the coefficient update, observations and rewards), the baseline assembles and solves its
one centralized QP.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import qpsolvers

from splitcbf_env.config import Connectivity, Obstacle, Robot, Scenario, Sensing, Task
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.world import World, initial_state
from splitcbf_env.fused.step import FusedStep
from splitcbf_env.safety.problem import FilterStatus
from splitcbf_env.simulate import baseline_reference

from .common import median_ms
from .robotarium_baseline import si_barrier_certificate

__all__ = ["BASELINE_SOLVERS", "grid_scenario", "measure_scaling"]

SPACING = 45.0  # grid spacing of the robots (radius 15: 15 units of free space between them)
RADIUS = 15.0
V_MAX = 15.0
BASELINE_SOLVERS = ("osqp", "quadprog")


def grid_scenario(n: int) -> Scenario:
    """N robots on a square grid, three tasks just outside it, an obstacle in every 4th cell."""
    cols = math.ceil(math.sqrt(n))
    side = SPACING * (cols - 1)
    mid = side / 2.0
    robots = tuple(
        Robot((SPACING * (k % cols), SPACING * (k // cols)), RADIUS, V_MAX) for k in range(n)
    )
    # generous: twice the time the farthest robot needs at full speed, plus 10 s
    deadline = 2.0 * math.hypot(side + 60.0, side + 60.0) / V_MAX + 10.0
    tasks = tuple(
        Task(c, 30.0, deadline) for c in ((side + 60.0, mid), (-60.0, mid), (mid, side + 60.0))
    )
    rows = math.ceil(n / cols)
    cells = [
        (SPACING * (c + 0.5), SPACING * (r + 0.5)) for r in range(rows - 1) for c in range(cols - 1)
    ]
    return Scenario(
        name=f"grid_{n}",
        robots=robots,
        tasks=tasks,
        sensing=Sensing(range=100.0),
        connectivity=Connectivity((mid, mid), side + 200.0),
        obstacles=tuple(Obstacle(c, 8.0) for c in cells[::4]),
    )


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    start = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - start


def measure_scaling(n: int, steps: int) -> dict[str, Any]:
    """Median ms per step over ``steps`` steps (after 3 untimed ones) for ours and the baseline."""
    world = World.from_scenario(grid_scenario(n))
    state = initial_state(world, world.x0[None])
    gain = world.scenario.controller.gain
    fused = FusedStep(
        world, velocity_mode=True, observation=ObservationConfig(), reward=RewardConfig()
    )
    v_max = world.v_max[None, :, None]
    solvers = [s for s in BASELINE_SOLVERS if s in qpsolvers.available_solvers]
    ours: list[float] = []
    baseline: dict[str, list[float]] = {s: [] for s in solvers}
    rows, relaxed, clearance = 0, 0, math.inf
    for _ in range(steps + 3):
        u_ref = baseline_reference(world, state)
        for solver in solvers:
            _, elapsed = _timed(
                si_barrier_certificate, state.x[0], u_ref[0], 2.0 * RADIUS, gain, V_MAX, solver
            )
            baseline[solver].append(elapsed)
        problem = fused.filter(state, u_ref, full=True).problem  # untimed: the rows' count
        rows = max(rows, int(np.max(np.sum(problem.valid, axis=-1))))
        (state, out), elapsed = _timed(fused, state, np.clip(u_ref / v_max, -1.0, 1.0))
        ours.append(elapsed)
        relaxed += int(np.sum(out.status != FilterStatus.OK))
        clearance = min(clearance, float(out.robot_clearance[0]))
    return {
        "robots": n,
        "steps": steps,
        "ours_ms": median_ms(ours[3:]),
        "ours_max_rows_per_robot": rows,
        "ours_not_ok_robot_steps": relaxed,
        "ours_min_robot_clearance": clearance,
        "baseline_ms": {s: median_ms(t[3:]) for s, t in baseline.items()},
        "baseline_pairs": n * (n - 1) // 2,
        "baseline_variables": 2 * n,
    }
