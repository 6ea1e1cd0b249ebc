"""The ``splitcbf`` command: ``simulate``, ``scenarios`` and ``scenario show``."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .config import (
    BUILTIN_SCENARIOS,
    Communication,
    Failure,
    Scenario,
    ScenarioError,
    builtin_toml,
    load_scenario,
    scenario_to_toml,
)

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


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ScenarioError(f"expected a number, got {text!r}") from None


def _failure(text: str) -> Failure:
    robot, sep, at = text.partition("@")
    if not sep or not robot.strip().isdigit():
        raise ScenarioError(f"--fail: expected ROBOT@TIME (e.g. 1@4.5), got {text!r}")
    try:
        return Failure(int(robot), _number(at))
    except ScenarioError as exc:
        raise ScenarioError(f"--fail {text}: {exc}") from None


def _overrides(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario with ``--fail``, ``--comm-range`` and ``--dropout`` applied."""
    changes: dict[str, Any] = {}
    if args.fail:
        added = tuple(_failure(text) for text in args.fail)
        try:
            changes["failures"] = replace(scenario, failures=scenario.failures + added).failures
        except ScenarioError as exc:
            raise ScenarioError(f"--fail: {exc}") from None
    if args.comm_range is not None or args.dropout is not None:
        comm = scenario.communication or Communication()
        for flag, key, text in (
            ("--comm-range", "range", args.comm_range),
            ("--dropout", "dropout", args.dropout),
        ):
            if text is not None:
                try:
                    comm = replace(comm, **{key: _number(text)})
                except ScenarioError as exc:
                    raise ScenarioError(f"{flag}: {exc}") from None
        changes["communication"] = comm
    return replace(scenario, **changes)


def _simulate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from .plotting import plot_all
    from .simulate import simulate

    scenario = _overrides(load_scenario(args.scenario), args)
    out = Path(args.out or Path("runs") / scenario.name)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(
        total=scenario.steps, desc=scenario.name, unit="step", file=sys.stderr, disable=args.quiet
    ) as bar:
        traj, summary = simulate(
            scenario, seed=args.seed, backend=args.backend, solver=args.solver, progress=bar.update
        )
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


def _training_command(args: argparse.Namespace) -> int:
    """Dispatch ``train``/``evaluate``/``compare`` to the training subpackage (imports SB3)."""
    from .training import evaluate, train

    runner = {
        "train": (train.build_parser, train.run),
        "evaluate": (evaluate.add_evaluate_args, evaluate.run_evaluate),
        "compare": (evaluate.add_compare_args, evaluate.run_compare),
    }[args.command]
    parsed = runner[0](argparse.ArgumentParser(prog=f"splitcbf {args.command}")).parse_args(
        args.rest
    )
    return runner[1](parsed)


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
    sim.add_argument(
        "--fail",
        action="append",
        metavar="ROBOT@TIME",
        help="robot ROBOT fails at TIME s (repeatable; adds to the scenario's [[failures]])",
    )
    sim.add_argument(
        "--comm-range", metavar="R", help="robots exchange splitting weights within R only"
    )
    sim.add_argument("--dropout", metavar="P", help="probability that a link is down at a step")
    sim.set_defaults(func=_simulate)
    for name, helptext in (
        ("train", "train a shared policy with SB3 (needs the train extra)"),
        ("evaluate", "evaluate a policy on fixed seeds"),
        ("compare", "learned policy with/without filter vs baselines"),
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
