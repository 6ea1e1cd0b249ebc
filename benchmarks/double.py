"""Double integrators, measured on seeded families against single integrators (docs/model.md §9.8).

``python -m benchmarks.double [--seeds 50] [--json PATH]`` runs the pure CBF baseline on the
unblocked and blocked families (:mod:`splitcbf_env.families`) and on the corridor variants of
:mod:`benchmarks.walls`, each once with single integrators and once with every robot a double
integrator (:func:`~splitcbf_env.families.as_double_integrators`, a_max 30), and prints a
Markdown table: scenarios with every task met, robot-steps in contact with a robot or an
obstacle (walls count as obstacles) and the smallest clearances, steps at which some body crosses a wall, the largest speed
over v_max and acceleration over a_max, and the steps with a relaxed row by kind.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env.config import Scenario
from splitcbf_env.families import as_double_integrators, blocked, unblocked
from splitcbf_env.simulate import simulate

from .walls import START, tally, variant

__all__ = ["FAMILIES", "measure"]

FAMILIES: dict[str, tuple[Callable[[int], Scenario], float]] = {
    "unblocked": (unblocked, 0.0),
    "blocked": (blocked, 0.0),
    "corridor": (variant, START),
}
"""Each family: its scenario of a seed, and the start perturbation radius (``randomize``)."""


def measure(family: str, seeds: int, double: bool) -> dict[str, Any]:
    """The family's totals over ``seeds`` scenarios (module docstring)."""
    make, randomize = FAMILIES[family]
    out: dict[str, Any] = {"scenarios": seeds, "all_met": 0, "robot_collisions": 0}
    out |= {"obstacle_collisions": 0, "penetration_steps": 0, "relaxed_by_kind": {}}
    out |= {"max_speed_ratio": 0.0, "max_accel_ratio": 0.0}
    out |= {"min_robot_clearance": np.inf, "min_obstacle_clearance": np.inf}
    for seed in range(seeds):
        s = make(seed)
        s = as_double_integrators(s) if double else s
        traj, summary = simulate(s, seed=seed, randomize=randomize)
        out["all_met"] += all(t["satisfied"] for t in summary["tasks"])
        tally(out, s, traj, summary)
        for key in ("min_robot_clearance", "min_obstacle_clearance"):
            if summary[key] is not None:
                out[key] = min(out[key], summary[key])
        v_max = np.array([r.v_max for r in s.robots])
        speed = np.linalg.norm(traj.v if double else traj.u, axis=-1)  # (T(+1), N)
        out["max_speed_ratio"] = max(out["max_speed_ratio"], float(np.max(speed / v_max)))
        if double:
            a_max = np.array([r.a_max for r in s.robots], dtype=float)
            accel = np.linalg.norm(traj.a, axis=-1) / a_max
            out["max_accel_ratio"] = max(out["max_accel_ratio"], float(np.max(accel)))
    return out


def table(rows: list[tuple[str, bool, dict[str, Any]]]) -> str:
    """The Markdown table of :func:`measure`'s results."""
    head = (
        "| family | robots | scenarios | all tasks met | contacts robot / obstacle or wall | "
        "min clearance robot / obstacle or wall | wall penetrations (steps) | max \\|v\\|/v_max | max \\|a\\|/a_max | "
        "steps with a relaxed row |"
    )
    lines = [head, "|" + "---|" * 10]
    for family, double, r in rows:
        kinds = ", ".join(f"{k} {v}" for k, v in r["relaxed_by_kind"].items() if v) or "none"
        accel = f"{r['max_accel_ratio']:.4f}" if double else "-"
        lines.append(
            f"| {family} | {'double' if double else 'single'} integrators | {r['scenarios']} | "
            f"{r['all_met']} | {r['robot_collisions']} / {r['obstacle_collisions']} | "
            f"{r['min_robot_clearance']:.3g} / {r['min_obstacle_clearance']:.3g} | "
            f"{r['penetration_steps']} | {r['max_speed_ratio']:.4f} | {accel} | {kinds} |"
        )
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=50)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    rows = [(f, d, measure(f, args.seeds, d)) for f in FAMILIES for d in (False, True)]
    print(table(rows))
    if args.json is not None:
        results = {f"{f}_{'double' if d else 'single'}": r for f, d, r in rows}
        args.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
