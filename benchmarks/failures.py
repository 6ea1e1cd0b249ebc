"""Hand-over under robot failures and limited communication, measured on seeded families.

``python -m benchmarks.failures [--seeds 50] [--json PATH] [--plot PATH] [--replot]`` runs the pure CBF
baseline on the ``blocked`` and ``failure`` families (splitcbf_env.families) for both protocols,
with the global coefficient update and with the local one of docs/model.md §9.2 at several
communication ranges and dropout rates, prints a Markdown table and writes JSON and a plot.

Per configuration it reports: the share of scenarios whose every task is met, collisions
(robot-steps in contact, all kinds) and those with a failed robot, and the worst drift of the
coefficient sum, ``max (1 - sum_i alpha_i)`` over the steps at which the task is pending and some
robot can still serve it (0 up to rounding for the global update, the held share otherwise), and
the longest time such a share stayed stranded.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env import families
from splitcbf_env.config import Communication, Scenario
from splitcbf_env.simulate import Trajectory, simulate

__all__ = ["CONFIGS", "measure", "run_config", "sum_drift"]

# (label, communication table or None for the global update)
CONFIGS: tuple[tuple[str, Communication | None], ...] = (
    ("global", None),
    ("local, unlimited", Communication()),
    ("range 300", Communication(range=300.0)),
    ("range 200", Communication(range=200.0)),
    ("range 100", Communication(range=100.0)),
    ("dropout 0.1", Communication(dropout=0.1)),
    ("dropout 0.3", Communication(dropout=0.3)),
)
FAMILIES: dict[str, Callable[[int, str], Scenario]] = {
    "blocked": families.blocked,
    "failure": families.failure,
}


def sum_drift(scenario: Scenario, traj: Trajectory, summary: dict[str, Any]) -> tuple[float, float]:
    """Worst ``1 - sum_i alpha_{m,i}`` and the longest time (s) it stayed above 1e-9.

    Both over the steps at which task m is pending and some robot can still serve it.
    """
    worst, longest = 0.0, 0.0
    for m, (task, out) in enumerate(zip(scenario.tasks, summary["tasks"], strict=True)):
        end = np.inf if out["satisfied_at"] is None else out["satisfied_at"] - 1e-9
        pending = (traj.t < end) & (traj.t <= task.deadline)
        can = np.any((traj.h[:, m] >= 0.0) & ~traj.failed, axis=-1)
        drift = np.where(pending & can, 1.0 - traj.alpha[:, m].sum(-1), 0.0)
        worst = max(worst, float(np.max(drift)))
        run = 0
        for off in drift > 1e-9:
            run = run + 1 if off else 0
            longest = max(longest, run * scenario.dt)
    return worst, longest


def _failed_contacts(scenario: Scenario, traj: Trajectory) -> int:
    """Robot-steps in which a live robot touches a failed one."""
    radius = np.array([r.radius for r in scenario.robots])
    gap = np.linalg.norm(traj.x[:, :, None] - traj.x[:, None, :], axis=-1)
    gap = gap - (radius[:, None] + radius[None, :])
    pair = ~traj.failed[:, :, None] & traj.failed[:, None, :]
    return int(np.sum(np.any(pair & (gap < 0.0), axis=-1)))


def run_config(
    family: str, protocol: str, comm: Communication | None, seeds: range
) -> dict[str, Any]:
    """Outcomes of one family, protocol and communication setting over ``seeds``."""
    met, collisions, failed_contacts, drift, stranded = 0, 0, 0, 0.0, 0.0
    for seed in seeds:
        scenario = replace(FAMILIES[family](seed, protocol), communication=comm)
        traj, summary = simulate(scenario, seed=seed)
        met += all(t["satisfied"] for t in summary["tasks"])
        collisions += summary["robot_collisions"] + summary["obstacle_collisions"]
        failed_contacts += _failed_contacts(scenario, traj)
        worst, longest = sum_drift(scenario, traj, summary)
        drift, stranded = max(drift, worst), max(stranded, longest)
    return {
        "met": met,
        "scenarios": len(seeds),
        "rate": met / len(seeds),
        "collisions": collisions,
        "failed_robot_collisions": failed_contacts,
        "max_sum_drift": drift,
        "longest_stranded_s": stranded,
    }


def measure(seeds: range) -> dict[str, Any]:
    """Every family x protocol x configuration."""
    results: dict[str, Any] = {}
    for family in FAMILIES:
        for protocol in ("handover", "paper"):
            for label, comm in CONFIGS:
                key = f"{family}/{protocol}/{label}"
                results[key] = run_config(family, protocol, comm, seeds)
                print(key, results[key], flush=True)
    return results


def table(results: dict[str, Any], cell: Callable[[dict[str, Any]], str]) -> str:
    """Markdown table: one row per family and protocol, one column per configuration."""
    head = "| family | protocol | " + " | ".join(label for label, _ in CONFIGS) + " |"
    lines = [head, "|---|---|" + "---|" * len(CONFIGS)]
    for family in FAMILIES:
        for protocol in ("handover", "paper"):
            cells = [cell(results[f"{family}/{protocol}/{label}"]) for label, _ in CONFIGS]
            lines.append(f"| {family} | {protocol} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results: dict[str, Any], path: Path) -> None:
    """Success rate against range and against dropout, one line per family and protocol."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ranges = [("range 100", 100), ("range 200", 200), ("range 300", 300)]
    fig, (ax_r, ax_d) = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    lines = [(f, p) for f in FAMILIES for p in ("handover", "paper")]
    for n, (family, protocol) in enumerate(lines):
        style = "-o" if protocol == "handover" else "--s"
        size = 11 - 2.5 * n  # coinciding points stay visible as nested markers
        rate = {label: results[f"{family}/{protocol}/{label}"]["rate"] for label, _ in CONFIGS}
        xs = [r for _, r in ranges] + [400]
        ys = [rate[label] for label, _ in ranges] + [rate["local, unlimited"]]
        (line,) = ax_r.plot(xs, ys, style, ms=size, label=f"{family}, {protocol}")
        ax_r.plot([450], [rate["global"]], "*", ms=size + 3, color=line.get_color())
        ax_d.plot(
            [0.0, 0.1, 0.3],
            [rate["local, unlimited"], rate["dropout 0.1"], rate["dropout 0.3"]],
            style,
            ms=size,
            color=line.get_color(),
            label=f"{family}, {protocol}",
        )
    ax_r.set_xticks([100, 200, 300, 400, 450], ["100", "200", "300", "unlim.", "global"])
    ax_r.set_xlabel("communication range (local update; star: global update)")
    ax_r.set_ylabel("share of scenarios with every task met")
    ax_d.set_xlabel("link dropout probability (unlimited range, local update)")
    ax_d.set_xticks([0.0, 0.1, 0.3])
    for ax in (ax_r, ax_d):
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    ax_d.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="seeds 0..S-1 of each family")
    parser.add_argument("--json", default="benchmarks/failures.json")
    parser.add_argument("--plot", default="docs/figures/failures_communication.png")
    parser.add_argument("--replot", action="store_true", help="plot the JSON, measure nothing")
    args = parser.parse_args()
    if args.replot:
        results = json.loads(Path(args.json).read_text())
    else:
        results = measure(range(args.seeds))
        Path(args.json).write_text(json.dumps(results, indent=1) + "\n")
    plot(results, Path(args.plot))
    print("tasks met (scenarios), collisions in brackets where any:")
    print(
        table(
            results,
            lambda c: (
                f"{c['met']}/{c['scenarios']}"
                + (f" ({c['collisions']} coll.)" if c["collisions"] else "")
            ),
        )
    )
    print("\nworst drift of sum alpha / longest time a share stayed stranded (s):")
    print(table(results, lambda c: f"{c['max_sum_drift']:.2g} / {c['longest_stranded_s']:.2f}"))


if __name__ == "__main__":
    main()
