"""Seeded generators of scenario families used to measure the splitting protocols (docs/model.md §3).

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

``crossing_paths(seed, moving)``: 3-5 robots, one task whose nearest robot has 4-7 s of slack
beyond a 2 s deadline margin; 1-3 obstacles, each moving at 3-9 (the robots' top speed is 15)
across a robot's straight path (the first across the nearest robot's) within 1 s of the time
that robot passes there, never across the task disc. ``moving=False`` gives the same scenario
with every obstacle still at its t = 0 position (docs/dynamics.md).

``as_unicycles(scenario, seed)``: the same scenario with every robot a unicycle (a random
heading, omega_max 3 rad/s, the default look-ahead). ``as_double_integrators(scenario)``: every
robot a double integrator at rest, a_max 30 (docs/model.md §9.8; ``benchmarks/double.py``).

Run ``python -m splitcbf_env.families`` for the table in docs/dynamics.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .config import ControllerConfig, Failure, Obstacle, Robot, Scenario, Sensing, Task

__all__ = [
    "as_double_integrators",
    "as_unicycles",
    "blocked",
    "crossing_paths",
    "failure",
    "measure",
    "unblocked",
]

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
    if np.linalg.norm(a - obs) < r_obs + _RHO:  # a starts too near the task for this obstacle:
        r_obs = (gap - 2 * _RHO - 10.0) / 2.0  # a smaller one, 5 clear of the task and of a
        obs = _polar(c, lay.th_a, lay.r_task + r_obs + _RHO + 5.0)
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


_MARGIN = 2.0  # s, deadline margin of the crossing family


def crossing_paths(seed: int, moving: bool = True) -> Scenario:
    """One scenario of the crossing family (see module docstring)."""
    rng = np.random.default_rng(seed)
    c, r_task = rng.uniform(150.0, 350.0, size=2), float(rng.uniform(30.0, 50.0))
    robots: list[np.ndarray] = []
    while len(robots) < int(rng.integers(3, 6)):
        p = rng.uniform(0.0, 500.0, size=2)
        gap = float(np.linalg.norm(p - c)) - r_task
        if gap > 120.0 and all(np.linalg.norm(p - q) > 6 * _RHO for q in robots):
            robots.append(p)
    gaps = [float(np.linalg.norm(p - c)) - r_task for p in robots]
    lead = int(np.argmin(gaps))
    deadline = gaps[lead] / _V + _MARGIN + float(rng.uniform(4.0, 7.0))
    horizon = deadline + 1.0
    obstacles: list[Obstacle] = []
    for _ in range(200):
        if len(obstacles) >= int(rng.integers(1, 4)):
            break
        # the first obstacle crosses the leader's path, the others any robot that can make it
        able = [i for i, g in enumerate(gaps) if g / _V < deadline - _MARGIN]
        j = lead if not obstacles else int(rng.choice(able))
        a = robots[j]
        path = (c - a) / np.linalg.norm(c - a)
        frac = float(rng.uniform(0.3, 0.7))
        # with linear kappa a robot waits until its deadline row binds, then runs at full speed
        # to reach the task just before deadline - margin (docs/model.md §2)
        t_cross = deadline - _MARGIN - (1.0 - frac) * gaps[j] / _V + float(rng.uniform(-1.0, 1.0))
        speed, r_o = float(rng.uniform(3.0, 9.0)), float(rng.uniform(12.0, 22.0))
        turn = float(rng.choice([-1, 1])) * (math.pi / 2 + float(rng.uniform(-0.7, 0.7)))
        rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
        velocity = speed * rot @ path
        o0 = a + frac * gaps[j] * path - velocity * max(t_cross, 0.0)
        clear_start = all(np.linalg.norm(o0 - q) > r_o + 3 * _RHO for q in robots)
        clear_task = _segment_distance(c, o0, o0 + velocity * horizon) > r_task + r_o + 2 * _RHO
        if clear_start and clear_task:
            v = tuple(velocity) if moving else (0.0, 0.0)
            obstacles.append(Obstacle(tuple(o0), r_o, v))
    return Scenario(
        name=f"crossing_{seed}" + ("" if moving else "_static"),
        dt=0.05,
        horizon=horizon,
        deadline_margin=_MARGIN,
        robots=tuple(Robot(tuple(p), _RHO, _V) for p in robots),
        tasks=(Task(tuple(c), r_task, deadline),),
        obstacles=tuple(obstacles),
        sensing=Sensing(range=100.0),
    )


def as_unicycles(scenario: Scenario, seed: int, omega_max: float = 3.0) -> Scenario:
    """The same scenario with unicycle robots: headings uniform in [-pi, pi) (seeded)."""
    rng = np.random.default_rng(seed)
    robots = tuple(
        Robot(
            r.position,
            r.radius,
            r.v_max,
            dynamics="unicycle",
            heading=float(rng.uniform(-math.pi, math.pi)),
            omega_max=omega_max,
        )
        for r in scenario.robots
    )
    return replace(scenario, name=f"{scenario.name}_unicycle", robots=robots)


def as_double_integrators(
    scenario: Scenario, a_max: float = 30.0, robots: Iterable[int] | None = None
) -> Scenario:
    """The same scenario with double-integrator robots (every robot, or those of ``robots``;
    at rest at t = 0, |a| <= ``a_max``; docs/model.md §9.8)."""
    pick = range(len(scenario.robots)) if robots is None else frozenset(robots)
    team = tuple(
        Robot(r.position, r.radius, r.v_max, dynamics="double_integrator", a_max=a_max)
        if i in pick
        else r
        for i, r in enumerate(scenario.robots)
    )
    return replace(scenario, name=f"{scenario.name}_double", robots=team)


def measure(scenarios: Iterable[Scenario]) -> dict[str, Any]:
    """Run the CBF baseline on each scenario; totals of what docs/dynamics.md reports.

    Returns the number of scenarios, those with every task met, robot-steps in contact with a
    teammate or an obstacle, the smallest robot and obstacle clearances, the smallest clearance
    of the filtered discs (radius + look-ahead about a unicycle's look-ahead point; the bodies
    for single integrators), steps with a relaxed row by kind, and the largest |v| / v_max and
    |omega| / omega_max of unicycle robots.
    """
    from .core.world import World
    from .simulate import simulate

    out: dict[str, Any] = {
        "scenarios": 0,
        "met": 0,
        "robot_collisions": 0,
        "obstacle_collisions": 0,
        "min_robot_clearance": math.inf,
        "min_obstacle_clearance": math.inf,
        "min_filtered_clearance": math.inf,
        "relaxed_by_kind": {},
        "max_v_ratio": 0.0,
        "max_omega_ratio": 0.0,
    }
    for scenario in scenarios:
        traj, summary = simulate(scenario)
        out["scenarios"] += 1
        out["met"] += all(t["satisfied"] for t in summary["tasks"])
        for key in ("robot_collisions", "obstacle_collisions"):
            out[key] += summary[key]
        for key in ("min_robot_clearance", "min_obstacle_clearance"):
            if summary[key] is not None:
                out[key] = min(out[key], summary[key])
        gaps = World.from_scenario(scenario).clearances(traj.x, traj.t, traj.heading)
        lowest = min((float(np.min(g)) for g in gaps if g.size), default=math.inf)
        out["min_filtered_clearance"] = min(out["min_filtered_clearance"], lowest)
        for kind, count in summary["relaxed_by_kind"].items():
            out["relaxed_by_kind"][kind] = out["relaxed_by_kind"].get(kind, 0) + count
        for i, r in enumerate(scenario.robots):
            if r.is_unicycle:
                v, w = np.abs(traj.u_unicycle[:, i]).max(axis=0)
                out["max_v_ratio"] = max(out["max_v_ratio"], float(v) / r.v_max)
                out["max_omega_ratio"] = max(out["max_omega_ratio"], float(w) / r.omega_limit)
    return out


def _table(rows: list[tuple[str, Callable[[int], Scenario]]], seeds: range) -> str:
    head = (
        "| family | scenarios | all deadlines met | collisions (robot-steps) | min clearance "
        "obstacle / robot | min clearance, filtered discs | steps with a relaxed row "
        "(obstacle, robot, deadline) | max \\|v\\|/v_max, \\|omega\\|/omega_max |"
    )
    lines = [head, "|" + "---|" * 8]
    for label, make in rows:
        r = measure(make(seed) for seed in seeds)
        kinds = r["relaxed_by_kind"]
        uni = f"{r['max_v_ratio']:.4f}, {r['max_omega_ratio']:.4f}" if r["max_v_ratio"] else "-"
        lines.append(
            f"| {label} | {r['scenarios']} | {r['met']}/{r['scenarios']} | "
            f"{r['robot_collisions'] + r['obstacle_collisions']} | "
            f"{r['min_obstacle_clearance']:.3f} / {r['min_robot_clearance']:.3f} | "
            f"{r['min_filtered_clearance']:.3f} | "
            f"{kinds.get('obstacle', 0)}, {kinds.get('robot', 0)}, {kinds.get('deadline', 0)} | "
            f"{uni} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    seeds = range(50)
    print(
        _table(
            [
                ("crossing, moving obstacles", lambda s: crossing_paths(s)),
                ("crossing, same obstacles still", lambda s: crossing_paths(s, moving=False)),
                ("crossing, moving, unicycles", lambda s: as_unicycles(crossing_paths(s), s)),
                ("unblocked, single integrators", lambda s: unblocked(s)),
                ("unblocked, unicycles", lambda s: as_unicycles(unblocked(s), s)),
            ],
            seeds,
        )
    )
