"""Evaluate policies through the PettingZoo env on fixed seeds, and compare them.

``splitcbf evaluate`` and ``splitcbf compare`` run :func:`evaluate` and :func:`compare`. Episode
``e`` uses seed ``seed + e`` for the env (randomized starts) and the policy, for every policy, so
all policies face the same starts. Per-episode metrics are computed from the env's per-step
infos: targets detected, tasks satisfied, deadlines missed, collisions (robot-steps in contact),
interventions (mean |u_safe - u_nominal| over robots and steps), relaxed steps (steps in which any
robot's filter relaxed a row) and energy (sum over steps and robots of |u|^2 / v_max^2 dt).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env.agents import make_policy, policy_action_mode, rollout
from splitcbf_env.config import load_scenario
from splitcbf_env.envs.batched import BatchedEnv, Transition
from splitcbf_env.errors import UsageError, non_negative_float, positive_int
from splitcbf_env.safety.problem import FilterStatus

__all__ = ["compare", "episode_metrics", "evaluate", "main", "summarize"]

METRICS = (
    "targets_detected",
    "tasks_satisfied",
    "deadlines_missed",
    "collisions",
    "intervention",
    "relaxed_steps",
    "energy",
)


def episode_metrics(steps: list[Transition], dt: float, v_max: np.ndarray) -> dict[str, float]:
    """Metrics of copy 0's episode from a :func:`~splitcbf_env.agents.rollout` (reset first)."""
    moves = steps[1:]
    info = {k: np.stack([tr.info[k][0] for tr in moves]) for k in ("u_safe", "u_nominal")}
    final = moves[-1].info
    collision = np.stack([tr.info["collision"][0] for tr in moves])
    status = np.stack([tr.info["filter_status"][0] for tr in moves])
    return {
        "targets_detected": float(final["targets_detected"][0, 0]),
        "tasks_satisfied": float(np.sum(final["tasks_satisfied"][0, 0])),
        "deadlines_missed": float(np.sum(final["deadline_missed"][0, 0])),
        "collisions": float(np.sum(collision)),
        "intervention": float(np.mean(np.linalg.norm(info["u_safe"] - info["u_nominal"], axis=-1))),
        "relaxed_steps": float(np.sum(np.any(status == FilterStatus.RELAXED, axis=-1))),
        "energy": float(np.sum(np.sum(info["u_safe"] ** 2, axis=-1) / v_max**2) * dt),
    }


def summarize(episodes: list[dict[str, float]]) -> dict[str, dict[str, float | None]]:
    """Mean and 95% confidence half-width (Student t) of every metric.

    With one episode there is no interval: ``ci95`` is ``None`` (JSON ``null``).
    """
    from scipy import stats

    out: dict[str, dict[str, float | None]] = {}
    for key in METRICS:
        values = np.array([ep[key] for ep in episodes])
        n = len(values)
        half = (
            float(stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / math.sqrt(n)) if n > 1 else None
        )
        out[key] = {
            "mean": float(values.mean()),
            "ci95": half,
            "min": float(values.min()),
            "max": float(values.max()),
        }
    return out


def _mode_and_randomize(
    policy: str, action_mode: str | None, randomize: float | None
) -> tuple[str, float]:
    config: dict[str, Any] = {}
    if policy_action_mode(policy) is None and ":" not in policy:
        from .sb3_policy import training_config

        config = training_config(Path(policy))[1]
    mode = action_mode or policy_action_mode(policy) or config.get("action_mode", "coverage")
    return mode, config.get("randomize", 30.0) if randomize is None else randomize


def evaluate(
    scenario: str,
    policy: str,
    episodes: int,
    seed: int,
    safety_filter: bool = True,
    action_mode: str | None = None,
    randomize: float | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes; return per-episode metrics and their summary."""
    mode, radius = _mode_and_randomize(policy, action_mode, randomize)
    backend = "exact" if safety_filter else "off"
    env = BatchedEnv(scenario, 1, action_mode=mode, backend=backend, randomize=radius)
    agent = make_policy(policy, env)
    rows = [
        episode_metrics(rollout(env, agent, seed + e), env.world.dt, env.world.v_max)
        for e in range(episodes)
    ]
    return {
        "scenario": env.scenario.name,
        "policy": policy,
        "episodes": episodes,
        "seed": seed,
        "safety_filter": safety_filter,
        "action_mode": mode,
        "randomize": radius,
        "per_episode": rows,
        "summary": summarize(rows),
    }


def _cell(stat: dict[str, Any]) -> str:
    half = "-" if stat["ci95"] is None else f"{stat['ci95']:.3f}"
    return f"{stat['mean']:>12.3f} ±{half:>8s}"


def format_table(results: list[dict[str, Any]], labels: list[str]) -> str:
    """One row per result: mean ± 95% CI of every metric ("-" and a note with one episode)."""
    width = max(24, *(len(label) + 2 for label in labels))
    lines = [f"{'policy':{width}s}" + "".join(f"{k:>22s}" for k in METRICS)]
    for label, res in zip(labels, results, strict=True):
        lines.append(f"{label:{width}s}" + "".join(_cell(res["summary"][k]) for k in METRICS))
    if any(res["episodes"] == 1 for res in results):
        lines.append("n=1 episode: no confidence interval (-)")
    return "\n".join(lines)


def policy_label(policy: str) -> str:
    """A short table label: the policy's name, or ``folder/model.zip`` for a model path."""
    path = Path(policy)
    return policy if len(path.parts) < 2 else f"{path.parent.name}/{path.name}"


def compare(scenario: str, model: Path, episodes: int, seed: int, out: Path) -> dict[str, Any]:
    """Learned policy with and without the filter, the CBF baseline and random, same seeds."""
    runs = [
        ("learned + filter", str(model), True),
        ("learned, no filter", str(model), False),
        ("pure CBF baseline", "cbf", True),
        ("random + filter", "random", True),
    ]
    results = [evaluate(scenario, pol, episodes, seed, safety_filter=filt) for _, pol, filt in runs]
    labels = [label for label, _, _ in runs]
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "comparison.json", out / "comparison.png"]
    _plot_comparison(labels, results, files[1])
    progress = model.parent / "progress.csv"
    skipped = _curve_missing(progress)
    if skipped is None:
        baseline = results[2]["summary"]["targets_detected"]["mean"]
        files.append(out / "learning_curve.png")
        _plot_learning_curve(progress, files[-1], baseline)
    report = {
        "labels": labels,
        "results": results,
        "files": [str(f) for f in files],
        "learning_curve_skipped": skipped,
    }
    files[0].write_text(json.dumps(report, indent=2) + "\n")
    print(format_table(results, labels))
    if skipped is not None:
        print(f"no learning_curve.png: {skipped}")
    return report


def _curve_missing(progress: Path) -> str | None:
    """Why ``progress.csv`` gives no learning curve, or ``None`` when it does."""
    if not progress.is_file():
        return f"{progress} does not exist"
    if len(progress.read_text().splitlines()) < 2:
        return f"{progress} has no rows (no training episode finished; train longer)"
    return None


def _plot_comparison(labels: list[str], results: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ("targets_detected", "deadlines_missed", "collisions")
    fig, axes = plt.subplots(1, len(keys), figsize=(12, 3.6))
    for ax, key in zip(axes, keys, strict=True):
        means = np.array([r["summary"][key]["mean"] for r in results])
        half = np.array([r["summary"][key]["ci95"] or 0.0 for r in results])
        errs = np.stack([np.minimum(half, means), half])  # counts: no bar below 0
        ax.bar(range(len(labels)), means, yerr=errs, color=["C0", "C3", "C2", "C7"], capsize=4)
        ax.set_xticks(range(len(labels)), labels, rotation=20, ha="right", fontsize=8)
        ax.set_title(f"{key.replace('_', ' ')} per episode")
    fig.suptitle(
        f"{results[0]['scenario']}: {results[0]['episodes']} episodes, same seeds, mean ± 95% CI"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_learning_curve(progress: Path, path: Path, baseline: float) -> None:
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with progress.open() as f:
        rows = list(csv.DictReader(f))
    steps = [float(r["timesteps"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(steps, [float(r["targets"]) for r in rows], label="targets detected / episode")
    ax.plot(steps, [float(r["missed"]) for r in rows], label="deadlines missed / episode")
    ax.plot(steps, [float(r["collisions"]) for r in rows], label="collisions / episode")
    ax.axhline(baseline, color="C2", ls="--", lw=1, label="pure CBF baseline: targets (evaluation)")
    ax.set_xlabel("timesteps (robot-steps)")
    ax.set_title("training through the filter (last 50 episodes per point)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_evaluate_args(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf evaluate``."""
    p.add_argument(
        "--scenario", default="search", help="built-in name or TOML file (default search)"
    )
    p.add_argument(
        "--policy",
        default="cbf",
        help="cbf (the paper's controller), random, nearest, or PATH to a model.zip written by "
        "splitcbf train (default cbf)",
    )
    _add_episodes_and_seed(p)
    p.add_argument(
        "--no-filter",
        action="store_true",
        help="apply the policy's velocity clipped to the speed disc, without the safety filter",
    )
    p.add_argument(
        "--action-mode",
        choices=("coverage", "velocity"),
        default=None,
        help="env action mode (default: the model's, coverage for cbf and random, velocity for "
        "nearest)",
    )
    p.add_argument(
        "--randomize",
        type=non_negative_float,
        default=None,
        help="radius of the seeded start perturbation (default: the model's, else 30)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/evaluate/<scenario>)"
    )
    return p


def _add_episodes_and_seed(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--episodes", type=positive_int, default=50, help="episodes per policy (default 50)"
    )
    p.add_argument(
        "--seed",
        type=int,
        default=1000,
        help="episode e uses seed SEED + e for the starts and the policy (default 1000)",
    )


def add_compare_args(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf compare``."""
    p.add_argument(
        "--scenario", default="search", help="built-in name or TOML file (default search)"
    )
    p.add_argument(
        "--model",
        type=Path,
        required=True,
        help="model.zip written by splitcbf train (its config.json and progress.csv beside it)",
    )
    _add_episodes_and_seed(p)
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/compare/<scenario>)"
    )
    return p


def run_evaluate(args: argparse.Namespace) -> int:
    """Run a parsed ``evaluate`` command."""
    res = evaluate(
        args.scenario,
        args.policy,
        args.episodes,
        args.seed,
        not args.no_filter,
        args.action_mode,
        args.randomize,
    )
    out = args.out or Path("runs") / "evaluate" / res["scenario"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(res, indent=2) + "\n")
    label = policy_label(args.policy) + ("" if not args.no_filter else " (no filter)")
    print(format_table([res], [label]))
    print(f"wrote {out / 'evaluation.json'}")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    """Run a parsed ``compare`` command."""
    for path in (args.model, args.model.parent / "config.json"):
        if not path.is_file():
            raise UsageError(f"argument --model: {path} does not exist")
    out = args.out or Path("runs") / "compare" / load_scenario(args.scenario).name
    report = compare(args.scenario, args.model, args.episodes, args.seed, out)
    print(f"wrote {', '.join(report['files'])}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.evaluate``: ``splitcbf evaluate`` (same errors and exit status)."""
    from splitcbf_env.cli import main as cli

    return cli(["evaluate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
