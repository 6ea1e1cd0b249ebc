"""The ``splitcbf`` command: ``simulate``, ``scenarios``, ``scenario show``; ``train``,
``evaluate``, ``compare`` and ``sweep`` from the training subpackage."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import BUILTIN_SCENARIOS, builtin_toml, load_scenario, scenario_to_toml

__all__ = ["main"]


def _table(summary: dict[str, Any]) -> str:
    rows = [f"{'task':>4} {'deadline':>8} {'satisfied':>9} {'at (s)':>7} {'by':>3} {'missed':>6}"]
    for m, task in enumerate(summary["tasks"]):
        at = "-" if task["satisfied_at"] is None else f"{task['satisfied_at']:.2f}"
        by = "-" if task["satisfied_by"] is None else str(task["satisfied_by"])
        rows.append(
            f"{m:>4} {task['deadline']:>8.2f} {task['satisfied']!s:>9} {at:>7} {by:>3} "
            f"{task['missed']!s:>6}"
        )

    def gap(key: str) -> str:
        value = summary[key]
        return "-" if value is None else f"{value:.2f}"

    rows.append(
        f"collisions robot-robot {summary['robot_collisions']}, robot-obstacle "
        f"{summary['obstacle_collisions']}; min clearance robot {gap('min_robot_clearance')}, "
        f"obstacle {gap('min_obstacle_clearance')}; relaxed steps {summary['relaxed_steps']}; "
        f"QP failures {summary['qp_failures']}"
    )
    return "\n".join(rows)


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .plotting import plot_all
    from .safety.backend import FilterBackend
    from .simulate import simulate

    scenario = load_scenario(args.scenario)
    backend = FilterBackend(args.backend, args.solver)
    out = Path(args.out or Path("runs") / scenario.name)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(
        total=scenario.steps, desc=scenario.name, unit="step", file=sys.stderr, disable=args.quiet
    ) as bar:
        traj, summary = simulate(scenario, seed=args.seed, backend=backend, progress=bar.update)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    np.savez(out / "trajectory.npz", **traj.arrays())  # type: ignore[arg-type]  # numpy stub
    written = plot_all(scenario, traj, out)
    if args.gif:
        from .render import write_gif

        written.append(write_gif(scenario, traj, out / "episode.gif"))
    print(_table(summary))
    print(
        f"wrote {out / 'summary.json'}, {out / 'trajectory.npz'}, "
        + ", ".join(str(p) for p in written)
    )
    return 0


_TRAINING_COMMANDS = {
    "train": ("train", "build_parser", "run"),
    "evaluate": ("evaluate", "add_evaluate_args", "run_evaluate"),
    "compare": ("evaluate", "add_compare_args", "run_compare"),
    "sweep": ("sweep", "add_sweep_args", "run_sweep"),
}
"""command -> (module of the training subpackage, its parser builder, its runner)."""


def _training_command(args: argparse.Namespace) -> int:
    """Dispatch to the training subpackage, importing only the command's module (train: SB3)."""
    import importlib

    module_name, build, run = _TRAINING_COMMANDS[args.command]
    module = importlib.import_module(f"{__package__}.training.{module_name}")
    parser = getattr(module, build)(argparse.ArgumentParser(prog=f"splitcbf {args.command}"))
    return int(getattr(module, run)(parser.parse_args(args.rest)))


def _scenarios(_: argparse.Namespace) -> int:
    for name in BUILTIN_SCENARIOS:
        s = load_scenario(name)
        print(
            f"{name:12s} {len(s.robots)} robots, {len(s.tasks)} tasks, "
            f"{len(s.obstacles)} obstacles, {len(s.targets)} targets, horizon {s.horizon:g} s"
        )
    return 0


def _show(args: argparse.Namespace) -> int:
    if args.name in BUILTIN_SCENARIOS:
        print(builtin_toml(args.name), end="")
    else:
        print(scenario_to_toml(load_scenario(args.name)), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``splitcbf``."""
    parser = argparse.ArgumentParser(prog="splitcbf", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run the pure CBF baseline and write results")
    sim.add_argument("--scenario", default="paper_s1", help="built-in name or TOML file")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", default=None, help="output folder (default runs/<scenario>)")
    sim.add_argument("--backend", choices=("exact", "qpsolvers"), default="exact")
    sim.add_argument("--solver", default="osqp", help="qpsolvers solver for --backend qpsolvers")
    sim.add_argument("--gif", action="store_true", help="also write an animation episode.gif")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.set_defaults(func=_simulate)
    for name, helptext in (
        ("train", "train a shared policy (SB3; RLlib with --engine rllib)"),
        ("evaluate", "evaluate a policy on fixed seeds"),
        ("compare", "learned policy with/without filter vs baselines"),
        ("sweep", "Monte-Carlo safety sweep with exact confidence bounds"),
    ):
        cmd = sub.add_parser(name, help=helptext, add_help=False)
        cmd.set_defaults(func=_training_command, command=name, parser=cmd)
    lst = sub.add_parser("scenarios", help="list the built-in scenarios")
    lst.set_defaults(func=_scenarios)
    scn = sub.add_parser("scenario", help="scenario tools")
    scn_sub = scn.add_subparsers(dest="action", required=True)
    show = scn_sub.add_parser("show", help="print a scenario's TOML")
    show.add_argument("name", help="built-in name or TOML file")
    show.set_defaults(func=_show)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``splitcbf`` console script."""
    from .config import ScenarioError

    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if getattr(args, "func", None) is not _training_command and rest:
        parser.error(f"unrecognized arguments: {' '.join(rest)}")
    args.rest = rest
    try:
        return int(args.func(args))
    except ScenarioError as exc:
        print(f"splitcbf: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
