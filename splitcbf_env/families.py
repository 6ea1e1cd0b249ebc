"""Seeded generators of scenario families used to measure the splitting protocols (SPEC 3).

``blocked(seed)``: one task; the robot with the largest initial share (largest h) faces a disc
obstacle head-on on its straight path; a second robot has a clear path with 6-9 s to spare; 0-3
further robots have smaller shares and sit off that path.

``unblocked(seed)``: 3-7 robots, 1-3 tasks; each task has its own designated robot (a different one
per task, so no task needs a robot in two places at once) whose straight path leaves it 3-6 s of
slack; obstacles stay off every straight robot-to-task path.

``failure(seed)``: one task; robot 0 holds the largest initial share and fails at a random time
(docs/model.md §9.1) while robot 1, with 6-9 s to spare at the start, can still make the deadline
at full speed (even if it had not moved, it has at least 0.6 s to spare at the failure time: the
deadline margin 0.5 s plus one step); in half of the seeds a trailing robot sits behind robot 0
on the same ray, so the failed robot blocks its straight path; 0-2 further robots sit off robot
1's path and off robot 0's ray.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import ControllerConfig, Failure, Obstacle, Robot, Scenario, Sensing, Task

__all__ = ["blocked", "failure", "unblocked"]

_RHO, _V = 10.0, 15.0


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    s = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * ab)))


def _polar(center: np.ndarray, angle: float, dist: float) -> np.ndarray:
    return center + dist * np.array([math.cos(angle), math.sin(angle)])


@dataclass(frozen=True, slots=True)
class _Layout:
    """One task at c and two robots: a (the largest share) and b (6-9 s to spare)."""

    c: np.ndarray
    r_task: float
    deadline: float
    spare_b: float
    th_a: float
    a: np.ndarray
    b: np.ndarray


def _layout(rng: np.random.Generator) -> _Layout:
    c, r_task = np.array([250.0, 250.0]), 40.0
    deadline = float(rng.uniform(16.0, 22.0))
    spare_b = float(rng.uniform(6.0, 9.0))
    spare_a = spare_b + float(rng.uniform(0.5, 2.5))
    th_a = float(rng.uniform(0, 2 * math.pi))
    th_b = th_a + float(rng.choice([-1, 1]) * rng.uniform(math.radians(70), math.radians(150)))
    a = _polar(c, th_a, r_task + _V * (deadline - spare_a))
    b = _polar(c, th_b, r_task + _V * (deadline - spare_b))
    return _Layout(c, r_task, deadline, spare_b, th_a, a, b)


def _add_bystanders(
    rng: np.random.Generator,
    lay: _Layout,
    positions: list[np.ndarray],
    count: int,
    allowed: Callable[[np.ndarray], bool],
) -> None:
    """Up to ``count`` robots with less to spare than b, apart and off b's straight path."""
    for _ in range(count):
        for _try in range(200):
            spare = float(rng.uniform(-3.0, lay.spare_b - 1.5))
            dist = lay.r_task + _V * (lay.deadline - spare)
            p = _polar(lay.c, float(rng.uniform(0, 2 * math.pi)), dist)
            far = all(np.linalg.norm(p - q) > 4 * _RHO for q in positions)
            clear = _segment_distance(p, lay.b, lay.c) > 3 * _RHO + 5.0
            if far and clear and allowed(p):
                positions.append(p)
                break


def _one_task(lay: _Layout, name: str, positions: list[np.ndarray], **fields: Any) -> Scenario:
    return Scenario(
        name=name,
        dt=0.05,
        horizon=lay.deadline + 1.0,
        robots=tuple(Robot(tuple(p), _RHO, _V) for p in positions),
        tasks=(Task(tuple(lay.c), lay.r_task, lay.deadline),),
        sensing=Sensing(range=100.0),
        **fields,
    )


def blocked(seed: int, protocol: str = "handover") -> Scenario:
    """One scenario of the blocked family (see module docstring)."""
    rng = np.random.default_rng(seed)
    lay = _layout(rng)
    c, a = lay.c, lay.a
    r_obs = float(rng.uniform(18.0, 28.0))
    frac = float(rng.uniform(0.35, 0.6))
    gap = float(np.linalg.norm(a - c)) - lay.r_task
    obs = _polar(
        c, lay.th_a, lay.r_task + r_obs + _RHO + 5.0 + frac * max(gap - 2 * (r_obs + _RHO), 0)
    )
    positions = [a, lay.b]
    _add_bystanders(
        rng,
        lay,
        positions,
        int(rng.integers(0, 4)),
        lambda p: bool(np.linalg.norm(p - obs) > r_obs + 3 * _RHO),
    )
    return _one_task(
        lay,
        f"blocked_{seed}",
        positions,
        obstacles=(Obstacle(tuple(obs), r_obs),),
        controller=ControllerConfig(protocol=protocol),
    )


def unblocked(seed: int, protocol: str = "handover") -> Scenario:
    """One scenario of the unblocked family (see module docstring)."""
    rng = np.random.default_rng(seed)
    n, m = int(rng.integers(3, 8)), int(rng.integers(1, 4))
    robots: list[np.ndarray] = []
    while len(robots) < n:
        p = rng.uniform(0.0, 500.0, size=2)
        if all(np.linalg.norm(p - q) > 6 * _RHO for q in robots):
            robots.append(p)
    tasks: list[tuple[np.ndarray, float, float]] = []
    while len(tasks) < m:
        centre, radius = rng.uniform(50.0, 450.0, size=2), float(rng.uniform(30.0, 50.0))
        if any(np.linalg.norm(centre - q) < radius + _RHO + 5 for q in robots):
            continue
        if any(np.linalg.norm(centre - t[0]) < radius + t[1] for t in tasks):
            continue
        travel = (float(np.linalg.norm(robots[len(tasks)] - centre)) - radius) / _V
        tasks.append((centre, radius, travel + float(rng.uniform(3.0, 6.0))))
    obstacles: list[tuple[np.ndarray, float]] = []
    for _ in range(200):
        if len(obstacles) >= int(rng.integers(1, 4)):
            break
        o, r_o = rng.uniform(0.0, 500.0, size=2), float(rng.uniform(10.0, 25.0))
        clear = all(
            _segment_distance(o, q, t[0]) > r_o + 2 * _RHO + 5 for q in robots for t in tasks
        )
        apart = all(np.linalg.norm(o - t[0]) > r_o + t[1] for t in tasks)
        if clear and apart:
            obstacles.append((o, r_o))
    return Scenario(
        name=f"unblocked_{seed}",
        dt=0.05,
        horizon=max(t[2] for t in tasks) + 1.0,
        robots=tuple(Robot(tuple(p), _RHO, _V) for p in robots),
        tasks=tuple(Task(tuple(t[0]), t[1], t[2]) for t in tasks),
        obstacles=tuple(Obstacle(tuple(o), r) for o, r in obstacles),
        controller=ControllerConfig(protocol=protocol),
        sensing=Sensing(range=100.0),
    )


def failure(seed: int, protocol: str = "handover") -> Scenario:
    """One scenario of the failure family (see module docstring)."""
    rng = np.random.default_rng(seed)
    lay = _layout(rng)
    positions = [lay.a, lay.b]
    if rng.random() < 0.5:
        behind = float(np.linalg.norm(lay.a - lay.c)) + rng.uniform(35.0, 60.0)
        positions.append(_polar(lay.c, lay.th_a, behind))
    ray_end = positions[-1] if len(positions) == 3 else lay.a
    _add_bystanders(
        rng,
        lay,
        positions,
        int(rng.integers(0, 3)),
        lambda p: _segment_distance(p, ray_end, lay.c) > 3 * _RHO + 5.0,
    )
    at = float(rng.uniform(1.0, lay.spare_b - 0.6))
    return _one_task(
        lay,
        f"failure_{seed}",
        positions,
        failures=(Failure(0, round(at, 2)),),
        controller=ControllerConfig(protocol=protocol),
    )
