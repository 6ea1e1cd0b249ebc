"""Evaluate policies through the PettingZoo env on fixed seeds, and compare them.

``splitcbf evaluate`` and ``splitcbf compare`` run :func:`evaluate` and :func:`compare`. Episode
``e`` uses seed ``seed + e`` for the env (randomized starts) and the policy, for every policy, so
all policies face the same starts: the start radius defaults to :data:`DEFAULT_RANDOMIZE` (the
training default) for every policy. A trained policy (either engine) brings its scenario and
action mode from its ``config.json`` unless they are given, and refuses another action mode.
Loading a model is loading code: an RLlib checkpoint loads only with ``trust_model``
(``--trust-model``), an SB3 model without running its pickles (:mod:`.sb3_policy`).
With ``workers`` > 1 (or a Ray ``address``) every episode is a Ray task that builds a fresh env and policy
(:func:`run_episode`), so the per-episode results are the same as in one process. Per-episode metrics are computed from the env's per-step
infos: targets detected, tasks satisfied, deadlines missed, collisions (robot-steps in contact),
interventions (mean |u_safe - u_nominal| over robots and steps), relaxed steps (steps in which any
robot's filter relaxed a row) and energy (sum over steps and robots of |u|^2 / v_max^2 dt).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env import outputs
from splitcbf_env.agents import make_policy, policy_action_mode, rollout
from splitcbf_env.config import Scenario, check_randomize, load_scenario, scenario_from_dict
from splitcbf_env.envs.batched import BatchedEnv, Transition
from splitcbf_env.errors import (
    UsageError,
    checked_float,
    positive_int,
    scenario_name,
    seed_below,
)
from splitcbf_env.safety.problem import FilterStatus

from .curve import WINDOW
from .distributed import run_jobs
from .search_options import NO_SEARCH, Search, add_search_args

__all__ = [
    "DEFAULT_RANDOMIZE",
    "EpisodeJob",
    "compare",
    "episode_metrics",
    "evaluate",
    "main",
    "policy_settings",
    "run_episode",
    "summarize",
]

DEFAULT_RANDOMIZE = 30.0
"""The start radius of every evaluated policy unless given: ``splitcbf train``'s default."""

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


def policy_settings(
    policy: str,
    scenario: str | Path | Scenario | None = None,
    action_mode: str | None = None,
    randomize: float | None = None,
    trust_model: bool = False,
) -> tuple[Scenario, str, float]:
    """Scenario, action mode and start radius: the given ones, else the defaults.

    The scenario defaults to the trained policy's (else ``search``), the action mode to the
    trained policy's (another one is refused: the model's actions mean nothing in it), else the
    built-in policy's, else ``coverage``; the radius to :data:`DEFAULT_RANDOMIZE` for every
    policy (a note on stderr when a model was trained with another). A model whose loading
    runs code is refused here, before any worker starts, unless ``trust_model``.
    """
    config: dict[str, Any] = {}
    if policy_action_mode(policy) is None and ":" not in policy:
        from .trained import check_trust, training_config

        config = training_config(Path(policy))[1]
        check_trust(Path(policy), config["engine"], trust_model)
    if scenario is None:
        toml = config.get("scenario_toml")
        scenario = scenario_from_dict(tomllib.loads(toml)) if toml else "search"
    trained = config.get("action_mode")
    if action_mode is not None and trained is not None and action_mode != trained:
        raise UsageError(
            f"argument --action-mode: {action_mode}, but {policy} was trained in {trained} "
            f"mode; evaluate it in {trained} mode (leave --action-mode out)"
        )
    mode = action_mode or policy_action_mode(policy) or trained or "coverage"
    radius = DEFAULT_RANDOMIZE if randomize is None else randomize
    if randomize is None and config.get("randomize", radius) != radius:
        print(
            f"note: {policy} was trained with --randomize {config['randomize']:g}; evaluating "
            f"with the default {radius:g} (pass --randomize to choose)",
            file=sys.stderr,
        )
    return load_scenario(scenario), mode, radius


@dataclass(frozen=True, slots=True)
class EpisodeJob:
    """One evaluation episode: everything a Ray task needs to run it on its own."""

    scenario: Scenario
    policy: str
    seed: int
    action_mode: str
    backend: str
    randomize: float
    trust_model: bool = False
    search: Search = NO_SEARCH

    def env(self) -> BatchedEnv:
        """A fresh env of this job's settings."""
        return BatchedEnv(
            self.scenario,
            1,
            action_mode=self.action_mode,
            backend=self.backend,
            randomize=self.randomize,
            **self.search.env_options(),
        )


def run_episode(job: EpisodeJob) -> dict[str, float]:
    """A fresh env and policy, one episode with ``job.seed``: its metrics."""
    env = job.env()
    steps = rollout(env, make_policy(job.policy, env, job.trust_model), job.seed)
    return episode_metrics(steps, env.world.dt, env.world.v_max)


def evaluate(
    scenario: str | Path | Scenario | None,
    policy: str,
    episodes: int,
    seed: int,
    safety_filter: bool = True,
    action_mode: str | None = None,
    randomize: float | None = None,
    workers: int = 1,
    address: str | None = None,
    trust_model: bool = False,
    quiet: bool = False,
    search: Search = NO_SEARCH,
) -> dict[str, Any]:
    """Run ``episodes`` episodes; return per-episode metrics and their summary.

    ``scenario`` None takes the trained policy's (:func:`policy_settings`); ``workers`` > 1 or
    ``address`` runs the episodes as Ray tasks (:func:`run_episode`); ``trust_model`` allows a
    model whose loading runs code (an RLlib checkpoint); a progress bar over the episodes goes
    to stderr unless ``quiet``; ``search``: coverage memory and random target layouts.
    """
    from tqdm import tqdm

    sc, mode, radius = policy_settings(policy, scenario, action_mode, randomize, trust_model)
    backend = "exact" if safety_filter else "off"
    label = policy_label(policy) + ("" if safety_filter else " (no filter)")
    progress = partial(
        tqdm, total=episodes, desc=label, unit="episode", disable=quiet, file=sys.stderr
    )
    jobs = [
        EpisodeJob(sc, policy, seed + e, mode, backend, radius, trust_model, search)
        for e in range(episodes)
    ]
    if workers > 1 or address is not None:
        with progress() as bar:
            rows = run_jobs(run_episode, jobs, workers, address, on_result=lambda *_: bar.update())
    else:
        env = jobs[0].env()
        agent = make_policy(policy, env, trust_model)  # its errors before the bar
        rows = []
        with progress() as bar:
            for e in range(episodes):
                steps = rollout(env, agent, seed + e)
                rows.append(episode_metrics(steps, env.world.dt, env.world.v_max))
                bar.update()
    return {
        "scenario": sc.name,
        "policy": policy,
        "episodes": episodes,
        "seed": seed,
        "safety_filter": safety_filter,
        "action_mode": mode,
        "randomize": radius,
        **search.config(),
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


def compare(
    scenario: str,
    model: Path,
    episodes: int,
    seed: int,
    out: Path,
    trust_model: bool = False,
    quiet: bool = False,
    search: Search = NO_SEARCH,
) -> dict[str, Any]:
    """Learned policy with and without the filter, the CBF baseline and random, same seeds.

    Every policy runs on the learned policy's start randomization (its ``config.json``);
    ``trust_model``, ``quiet`` and ``search`` as for :func:`evaluate`.
    """
    from .trained import training_config

    radius = training_config(model)[1].get("randomize", DEFAULT_RANDOMIZE)
    runs = [
        ("learned + filter", str(model), True),
        ("learned, no filter", str(model), False),
        ("pure CBF baseline", "cbf", True),
        ("random + filter", "random", True),
    ]
    results = [
        evaluate(
            scenario,
            pol,
            episodes,
            seed,
            safety_filter=filt,
            randomize=radius,
            trust_model=trust_model,
            quiet=quiet,
            search=search,
        )
        for _, pol, filt in runs
    ]
    labels = [label for label, _, _ in runs]
    out.mkdir(parents=True, exist_ok=True)
    files = [out / "comparison.json", out / "comparison.png"]
    with outputs.atomic_path(files[1]) as tmp:
        _save(comparison_figure(labels, results), tmp)
    progress = (model if model.is_dir() else model.parent) / "progress.csv"
    skipped = _curve_missing(progress)
    if skipped is None:
        baseline = results[2]["summary"]["targets_detected"]["mean"]
        files.append(out / "learning_curve.png")
        with outputs.atomic_path(files[-1]) as tmp:
            _save(learning_curve_figure(progress, baseline), tmp)
    report = {
        "labels": labels,
        "results": results,
        "files": [str(f) for f in files],
        "learning_curve_skipped": skipped,
    }
    outputs.atomic_write_json(files[0], report)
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


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)


def comparison_figure(labels: list[str], results: list[dict[str, Any]]) -> Any:
    """Bars of the mean per episode of three counts, with their 95% CI cut at 0 (no negative
    count)."""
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
    return fig


def learning_curve_figure(progress: Path, baseline: float) -> Any:
    """The learning curve of ``progress.csv`` (:mod:`.curve`) and the baseline's targets."""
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
    ax.set_title(
        f"training through the filter (mean of up to the last {WINDOW} episodes per point)",
        fontsize=10,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


TRUST_NOTE = (
    "Loading a model is loading code: an SB3 model.zip loads only its weights and its plain JSON "
    "settings (no pickle runs) unless --trust-model; an RLlib checkpoint is a pickle and loads "
    "only with --trust-model; --policy module:Class runs that module (from PYTHONPATH or the "
    "installed packages, never the current folder; path/to/file.py:Class names a file)."
)


def add_trust_args(p: argparse.ArgumentParser) -> None:
    """``--trust-model`` and ``--quiet`` (``evaluate`` and ``compare``)."""
    p.add_argument(
        "--trust-model",
        action="store_true",
        help="load a model even where that runs code from its files (an RLlib checkpoint, an "
        "SB3 model with pickled policy settings): only for files you trust",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.epilog = TRUST_NOTE


def add_evaluate_args(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf evaluate``."""
    p.add_argument(
        "--scenario",
        type=scenario_name,
        default=None,
        help="default: the trained policy's scenario, else search",
    )
    p.add_argument(
        "--policy",
        default="cbf",
        help="cbf (the paper's controller), random, nearest, adversarial, oracle (knows every "
        "target: an upper reference), frontier (heads for the team's uncovered cells), a training output "
        "folder of either engine or a model in it, or module:Class / path/to/file.py:Class "
        "(a class built as Class(env)); default cbf",
    )
    add_episodes_args(p)
    p.add_argument(
        "--no-filter",
        action="store_true",
        help="apply the policy's velocity clipped to the speed disc, without the safety filter",
    )
    p.add_argument(
        "--action-mode",
        choices=("coverage", "velocity"),
        default=None,
        help="env action mode (default: the trained policy's, which is the only one it "
        "accepts; coverage for cbf and random, velocity for nearest, adversarial and oracle)",
    )
    p.add_argument(
        "--randomize",
        type=checked_float(check_randomize),
        default=None,
        help=f"radius of the seeded start perturbation, the same for every policy (default "
        f"{DEFAULT_RANDOMIZE:g}, the training default)",
    )
    add_search_args(p)
    outputs.add_out_args(p, "runs/evaluate/<scenario>")
    add_ray_args(p)
    add_trust_args(p)
    return p


def add_episodes_args(p: argparse.ArgumentParser, episodes: int = 50, seed: int = 1000) -> None:
    """``--episodes`` and ``--seed`` (episode e uses seed + e), with their defaults."""
    p.add_argument(
        "--episodes",
        type=positive_int,
        default=episodes,
        help=f"episodes per policy (default {episodes})",
    )
    p.add_argument(
        "--seed",
        type=seed_below(2**63),
        default=seed,
        help=f"episode e uses seed SEED + e for the starts and the policy (default {seed})",
    )


def add_ray_args(p: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--address`` (episodes as Ray tasks)."""
    p.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        metavar="K",
        help="episodes in parallel as Ray tasks (1: no Ray)",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="a running Ray cluster (default: start Ray here)",
    )


def add_compare_args(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf compare``."""
    p.add_argument(
        "--scenario",
        type=scenario_name,
        default="search",
        help="built-in name or TOML file (default search)",
    )
    p.add_argument(
        "--model",
        type=Path,
        required=True,
        help="model.zip written by splitcbf train (its config.json and progress.csv beside it)",
    )
    add_episodes_args(p)
    add_search_args(p)
    outputs.add_out_args(p, "runs/compare/<scenario>")
    add_trust_args(p)
    return p


def run_evaluate(args: argparse.Namespace) -> int:
    """Run a parsed ``evaluate`` command (in a :class:`~splitcbf_env.outputs.RunFolder`)."""
    sc = policy_settings(
        args.policy, args.scenario, args.action_mode, args.randomize, args.trust_model
    )[0]
    folder = outputs.RunFolder.of_command(args, "evaluate", sc)
    with folder as run:
        res = evaluate(
            args.scenario,
            args.policy,
            args.episodes,
            args.seed,
            not args.no_filter,
            args.action_mode,
            args.randomize,
            args.workers,
            args.address,
            args.trust_model,
            args.quiet,
            Search.of(args),
        )
        out = run.write_json("evaluation.json", res).parent
    label = policy_label(args.policy) + ("" if not args.no_filter else " (no filter)")
    print(format_table([res], [label]))
    print(f"wrote {out / 'evaluation.json'}")
    return 0


def run_compare(args: argparse.Namespace) -> int:
    """Run a parsed ``compare`` command."""
    for path in (args.model, args.model.parent / "config.json"):
        if not path.is_file():
            raise UsageError(f"argument --model: {path} does not exist")
    sc = load_scenario(args.scenario)
    folder = outputs.RunFolder.of_command(args, "compare", sc)
    with folder as run:
        report = compare(
            args.scenario,
            args.model,
            args.episodes,
            args.seed,
            run.path,
            args.trust_model,
            args.quiet,
            Search.of(args),
        )
    print(f"wrote {', '.join(report['files'])}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.evaluate``: ``splitcbf evaluate`` (same errors and exit status)."""
    from splitcbf_env.cli import main as cli

    return cli(["evaluate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
