"""The ``splitcbf`` command: simulate, train, evaluate, compare, sweep and the scenario tools.

A user error (a bad flag, a bad scenario field) is reported as one line naming the flag or field,
with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any, NoReturn, TextIO

import numpy as np

from . import __version__
from .config import (
    BUILTIN_SCENARIOS,
    Communication,
    Failure,
    Scenario,
    ScenarioError,
    builtin_toml,
    check_randomize,
    load_scenario,
    scenario_to_toml,
)
from .errors import UsageError, checked_float, scenario_name, seed_below
from .outputs import add_out_args, invoked_as

if TYPE_CHECKING:
    from .safety.backend import FilterBackend

__all__ = ["build_parser", "main"]

DESCRIPTION = """\
Multi-robot deadline tasks with split time-varying control barrier functions (splitcbf-env).

Run 'splitcbf COMMAND --help' for the options of a command."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are :class:`UsageError` (one line, exit status 2)."""

    def error(self, message: str) -> NoReturn:
        """Raise instead of printing the usage and exiting."""
        raise UsageError(f"{message} (see '{self.prog} --help')")


class _TopHelp(argparse.RawDescriptionHelpFormatter):
    """The top-level help: the description as written, one line per command."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, width=100)
        self._action_max_length = 14  # room for the longest command name before its help


def _plural(count: int, noun: str) -> str:
    return f"{count} {noun}" + ("" if count == 1 else "s")


def _table(summary: dict[str, Any]) -> str:
    def two_places(value: float | None) -> str:
        return "-" if value is None else f"{value:.2f}"

    header = f"{'task':>4} {'deadline':>8} {'satisfied':>9} {'at (s)':>7} {'by':>3} {'missed':>6}"
    rows = [f"{header} {'warned (s)':>10}"]
    for m, task in enumerate(summary["tasks"]):
        by = "-" if task["satisfied_by"] is None else str(task["satisfied_by"])
        rows.append(
            f"{m:>4} {task['deadline']:>8.2f} {task['satisfied']!s:>9} "
            f"{two_places(task['satisfied_at']):>7} {by:>3} {task['missed']!s:>6} "
            f"{two_places(task['warning_at']):>10}"
        )
    margin = summary["deadline_margin"]
    for m, task in enumerate(summary["tasks"]):
        if task["satisfied"] and not task["margin_met"]:
            rows.append(
                f"warning: task {m} was satisfied at {task['satisfied_at']:.2f} s, later than "
                f"deadline - deadline_margin = {task['deadline'] - margin:.2f} s (its deadline row "
                f"was relaxed in {task['deadline_relaxed_steps']} steps)"
            )

    failed = [
        f"robot {i} at {robot['failed_at']:.2f} s"
        for i, robot in enumerate(summary["robots"])
        if robot["failed_at"] is not None
    ]
    if failed:
        rows.append(f"failures: {', '.join(failed)}")
    rows.append(
        f"collisions robot-robot {summary['robot_collisions']}, robot-obstacle "
        f"{summary['obstacle_collisions']}; min clearance robot "
        f"{two_places(summary['min_robot_clearance'])}, obstacle "
        f"{two_places(summary['min_obstacle_clearance'])}; relaxed steps "
        f"{summary['relaxed_steps']}; QP failures {summary['qp_failures']}"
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

    from .outputs import RunFolder, atomic_path
    from .plotting import plot_all
    from .simulate import simulate

    scenario = _overrides(load_scenario(args.scenario), args)
    backend = _backend(args.backend, args.solver)
    folder = RunFolder.of_command(args, "simulate", scenario)
    with folder as run:
        with tqdm(
            total=scenario.steps,
            desc=scenario.name,
            unit="step",
            file=sys.stderr,
            disable=args.quiet,
        ) as bar:
            traj, summary = simulate(
                scenario,
                seed=args.seed,
                backend=backend,
                progress=bar.update,
                randomize=args.randomize,
            )
        written = [run.write_json("summary.json", summary)]
        with atomic_path(run.file("trajectory.npz")) as tmp:
            np.savez(tmp, **traj.arrays())  # type: ignore[arg-type]  # numpy stub
        written.append(run.path / "trajectory.npz")
        print(_table(summary), flush=True)  # the results before the figures are drawn
        from .render import gif_frames, write_gif

        images = 3 + (len(gif_frames(len(traj.t))) if args.gif else 0)
        with tqdm(
            total=images, desc="figures", unit="image", file=sys.stderr, disable=args.quiet
        ) as bar:
            with run.staged() as staging:
                figures = plot_all(scenario, traj, staging, summary, progress=bar.update)
            written += [run.path / p.name for p in figures]
            if args.gif:
                with atomic_path(run.file("episode.gif")) as tmp:
                    write_gif(scenario, traj, tmp, progress=bar.update)
                written.append(run.path / "episode.gif")
    print(f"wrote {', '.join(str(p) for p in written)} (and {run.path / 'run.json'})")
    return 0


def add_backend_arg(parser: argparse.ArgumentParser) -> None:
    """``--backend exact|qpsolvers`` (``simulate`` and ``sweep``)."""
    parser.add_argument(
        "--backend",
        choices=("exact", "qpsolvers"),
        default="exact",
        help="filter solver: the exact 2-D projection (default) or qpsolvers",
    )


def _backend(name: str, solver: str | None) -> FilterBackend:
    """The filter backend, its solver checked against the installed ones before anything runs."""
    if name != "qpsolvers" and solver is not None:
        raise UsageError("argument --solver: only used with --backend qpsolvers")
    from .safety.backend import FilterBackend

    try:
        return FilterBackend(name, solver or "osqp")
    except ValueError as exc:
        raise UsageError(f"argument --solver: {exc}") from None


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
    parser = _Parser(prog=f"splitcbf {args.command}", description=args.summary)
    parser = getattr(module, build)(parser)
    return int(getattr(module, run)(parser.parse_args(args.rest)))


def _scenarios(_: argparse.Namespace) -> int:
    for name in BUILTIN_SCENARIOS:
        s = load_scenario(name)
        counts = (
            _plural(len(s.robots), "robot"),
            _plural(len(s.tasks), "task"),
            _plural(len(s.obstacles), "obstacle"),
            _plural(len(s.targets), "target"),
            *([_plural(len(s.walls), "wall")] if s.walls else []),
        )
        print(f"{name:18s} {', '.join(counts)}, horizon {s.horizon:g} s")
    return 0


def _show(args: argparse.Namespace) -> int:
    if args.name in BUILTIN_SCENARIOS:
        print(builtin_toml(args.name), end="")
    else:
        print(scenario_to_toml(load_scenario(args.name)), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``splitcbf``."""
    parser = _Parser(prog="splitcbf", description=DESCRIPTION, formatter_class=_TopHelp)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", title="commands")
    sim = sub.add_parser(
        "simulate",
        help="run the paper's controller (pure CBF baseline) on a scenario; write metrics, figures",
        description="Run the paper's controller (eq. 13 filtered by eq. 19) for the scenario's "
        "horizon; print a summary and write summary.json, trajectory.npz and the figures.",
    )
    sim.add_argument(
        "--scenario",
        type=scenario_name,
        default="paper_s1",
        help="built-in name or TOML file (default paper_s1)",
    )
    sim.add_argument(
        "--seed",
        type=seed_below(2**63),
        default=0,
        help="seed of the --randomize start perturbation; without --randomize the run is "
        "deterministic and the seed is only recorded in summary.json (default 0)",
    )
    sim.add_argument(
        "--randomize",
        type=checked_float(check_randomize),
        default=0.0,
        metavar="R",
        help="move every start uniformly within R of the scenario's (seeded by --seed, never "
        "overlapping anything), as the env's randomize option does (default 0: the scenario's)",
    )
    add_out_args(sim, "runs/<scenario>")
    add_backend_arg(sim)
    sim.add_argument(
        "--solver",
        default=None,
        help="qpsolvers solver for --backend qpsolvers (default osqp; any installed one)",
    )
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
        ("train", "train a shared policy through the filter (SB3; RLlib with --engine rllib)"),
        ("evaluate", "evaluate a policy (built-in, trained or module:Class) on fixed seeds"),
        ("compare", "a learned policy with and without the filter against the baselines"),
        ("sweep", "Monte-Carlo safety sweep with exact (Clopper-Pearson) confidence bounds"),
    ):
        cmd = sub.add_parser(name, help=helptext, add_help=False)
        cmd.set_defaults(
            func=_training_command, command=name, summary=helptext[0].upper() + helptext[1:]
        )
    lst = sub.add_parser("scenarios", help="list the built-in scenarios")
    lst.set_defaults(func=_scenarios)
    scn = sub.add_parser("scenario", help="scenario tools: 'splitcbf scenario show NAME'")
    scn_sub = scn.add_subparsers(dest="action", required=True, metavar="ACTION")
    show = scn_sub.add_parser("show", help="print a scenario's TOML to copy and edit")
    show.add_argument("name", type=scenario_name, help="built-in name or TOML file")
    show.set_defaults(func=_show)
    return parser


def _one_line(original: Callable[..., None]) -> Callable[..., None]:
    """``warnings.showwarning`` printing a ``UserWarning`` (a scenario's) as ``warning: ...``,
    each message once (a scenario is validated again wherever the command rebuilds it)."""
    shown: set[str] = set()

    def show(
        message: Warning | str,
        category: type[Warning],
        filename: str,
        lineno: int,
        file: TextIO | None = None,
        line: str | None = None,
    ) -> None:
        if issubclass(category, UserWarning):
            if str(message) not in shown:
                shown.add(str(message))
                print(f"warning: {message}", file=sys.stderr)
        else:  # a library's warning: Python's own format
            original(message, category, filename, lineno, file, line)

    return show


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``splitcbf`` console script.

    Returns the exit status: 0, or 2 after printing a user error (:class:`ScenarioError`,
    :class:`UsageError`) as one line on stderr. Warnings such as a scenario's are printed as
    one line each (``warning: ...``).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        with warnings.catch_warnings(), invoked_as(["splitcbf", *argv]):
            warnings.showwarning = _one_line(warnings.showwarning)
            args, rest = parser.parse_known_args(argv)
            if getattr(args, "func", None) is not _training_command and rest:
                parser.error(f"unrecognized arguments: {' '.join(rest)}")
            args.rest = rest
            return int(args.func(args))
    except (ScenarioError, UsageError) as exc:
        print(f"splitcbf: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
