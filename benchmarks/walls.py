"""Walls, measured on a seeded family of corridor variants (docs/model.md §9.6).

``python -m benchmarks.walls [--seeds 50] [--json PATH]`` runs the pure CBF baseline on variants
of the ``corridor`` built-in: variant s shifts the corridor (its four walls) by a uniform offset
in [-40, 40] across the map and moves every start uniformly within 40 (``randomize``, seed s),
and prints a Markdown table: tasks met, robot-steps in contact with a wall, an obstacle or a
robot, wall penetrations (steps at which some robot's body crosses a wall, from the recorded
positions), the smallest wall clearance, and the steps with a relaxed row by kind.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env import load_scenario
from splitcbf_env.config import Scenario, Wall
from splitcbf_env.core.world import World
from splitcbf_env.simulate import simulate

__all__ = ["SHIFT", "START", "measure", "tally", "variant"]

SHIFT = 40.0
"""The largest shift of the corridor across the map."""
START = 40.0
"""The start perturbation radius (``randomize``)."""


def variant(seed: int) -> Scenario:
    """The corridor with its walls shifted by a seeded offset in [-SHIFT, SHIFT] along y."""
    base = load_scenario("corridor")
    dy = float(np.random.default_rng(seed).uniform(-SHIFT, SHIFT))
    walls = tuple(
        Wall((w.start[0], w.start[1] + dy), (w.end[0], w.end[1] + dy)) for w in base.walls
    )
    return replace(base, name=f"corridor_{seed}", walls=walls)


def tally(out: dict[str, Any], s: Scenario, traj: Any, summary: dict[str, Any]) -> np.ndarray:
    """Add one run's contacts, relaxed steps by kind and wall penetrations to ``out``; return its
    wall gaps ``(T + 1, N, W)`` (from the recorded positions)."""
    for key in ("robot_collisions", "obstacle_collisions"):
        out[key] += summary[key]
    for kind, steps in summary["relaxed_by_kind"].items():
        out["relaxed_by_kind"][kind] = out["relaxed_by_kind"].get(kind, 0) + steps
    world = World.from_scenario(s)
    gaps = world.wall_gaps(traj.x, world.radius)
    out["penetration_steps"] += int(np.sum(np.any(gaps < 0.0, axis=(1, 2))))
    return gaps


def measure(seeds: int) -> dict[str, Any]:
    """The family's totals over ``seeds`` variants (module docstring)."""
    out: dict[str, Any] = {"scenarios": seeds, "all_met": 0, "tasks": 0, "met": 0}
    out |= {"robot_collisions": 0, "obstacle_collisions": 0, "penetration_steps": 0}
    out |= {"min_wall_clearance": np.inf, "relaxed_steps": 0, "relaxed_by_kind": {}}
    for seed in range(seeds):
        s = variant(seed)
        traj, summary = simulate(s, seed=seed, randomize=START)
        met = sum(bool(t["satisfied"]) for t in summary["tasks"])
        out["tasks"] += len(s.tasks)
        out["met"] += met
        out["all_met"] += met == len(s.tasks)
        out["relaxed_steps"] += summary["relaxed_steps"]
        gaps = tally(out, s, traj, summary)
        out["min_wall_clearance"] = min(out["min_wall_clearance"], float(gaps.min()))
    return out


def table(r: dict[str, Any]) -> str:
    """The Markdown table of :func:`measure`'s result."""
    kinds = ", ".join(f"{k} {v}" for k, v in r["relaxed_by_kind"].items() if v) or "none"
    head = (
        "| scenarios | all tasks met | tasks met | contacts robot / obstacle or wall | "
        "wall penetrations (steps) | min wall clearance | steps with a relaxed row |"
    )
    row = (
        f"| {r['scenarios']} | {r['all_met']} | {r['met']} / {r['tasks']} | "
        f"{r['robot_collisions']} / {r['obstacle_collisions']} | {r['penetration_steps']} | "
        f"{r['min_wall_clearance']:.3f} | {r['relaxed_steps']} ({kinds}) |"
    )
    return f"{head}\n|---|---|---|---|---|---|---|\n{row}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    result = measure(args.seeds)
    print(table(result))
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
