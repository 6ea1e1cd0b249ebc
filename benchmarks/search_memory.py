"""Issue 19's figure and animation for docs/results.md ("Search with memory").

``figure``: targets detected per training episode against robot-steps, one line per training
run's ``progress.csv``, with evaluation results (``evaluation.json`` of ``splitcbf evaluate``)
as horizontal lines. ``gif``: one evaluation episode of a policy (a training folder or a
built-in) on a random target layout, drawn as ``splitcbf simulate --gif`` draws its episode.
``sensing``: where a policy's targets went, per episode on average: detected, sensed (some robot
centre came within the sensing range) but not detected, and never sensed.

    python -m benchmarks.search_memory figure --curve PPO=runs/ppo/progress.csv \\
        --line oracle=runs/eval/oracle/evaluation.json --out docs/figures/search_memory.png
    python -m benchmarks.search_memory gif --policy runs/ppo --coverage-memory 8 --seed 1000 \\
        --out docs/figures/search_memory.gif
    python -m benchmarks.search_memory sensing --policy runs/ppo --coverage-memory 8 \\
        --randomize-targets --episodes 20
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env.agents import make_policy, rollout
from splitcbf_env.config import Scenario, Target
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.render import write_gif
from splitcbf_env.simulate import Recorder
from splitcbf_env.training.curve import WINDOW
from splitcbf_env.training.evaluate import DEFAULT_RANDOMIZE, policy_settings
from splitcbf_env.training.search_options import Search


def _pairs(values: Sequence[str], flag: str) -> list[tuple[str, Path]]:
    pairs = []
    for value in values:
        label, sep, path = value.partition("=")
        if not sep or not label or not path:
            raise SystemExit(f"{flag}: expected LABEL=PATH, got {value!r}")
        pairs.append((label, Path(path)))
    return pairs


def figure(curves: list[tuple[str, Path]], lines: list[tuple[str, Path]]) -> Any:
    """Each run's targets per episode and each evaluation's mean as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.2, 4.0))
    for k, (label, path) in enumerate(curves):
        with path.open() as f:
            rows = list(csv.DictReader(f))
        steps = [float(r["timesteps"]) / 1e6 for r in rows]
        ax.plot(steps, [float(r["targets"]) for r in rows], color=f"C{k}", label=label)
    for k, (label, path) in enumerate(lines, start=len(curves)):
        mean = json.loads(path.read_text())["summary"]["targets_detected"]["mean"]
        ax.axhline(mean, color=f"C{k}", ls="--", lw=1, label=f"{label}: {mean:.2f}")
    ax.set_xlabel("training robot-steps (millions)")
    ax.set_ylabel("targets detected of 16")
    ax.set_title(
        f"search, random layouts: training episodes (mean of the last {WINDOW}) "
        "and evaluation (50 episodes)",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _policy_env(
    policy: str, search: Search, trust_model: bool, scenario: str | Path | Scenario | None
) -> tuple[Scenario, BatchedEnv, Any]:
    """The scenario (the trained policy's, else ``scenario``, else ``search``), a one-copy env
    of it in the policy's action mode with ``search``'s options, and the policy."""
    sc, mode, radius = policy_settings(policy, scenario, None, DEFAULT_RANDOMIZE, trust_model)
    env = BatchedEnv(sc, 1, action_mode=mode, randomize=radius, **search.env_options())
    return sc, env, make_policy(policy, env, trust_model)


def gif(
    policy: str,
    search: Search,
    seed: int,
    out: Path,
    trust_model: bool = False,
    scenario: str | Path | Scenario | None = None,
) -> Path:
    """One episode of ``policy`` through the filter with ``seed`` (on the trained policy's
    scenario, else ``scenario``, else ``search``); its animation."""
    sc, env, agent = _policy_env(policy, search, trust_model, scenario)
    steps = rollout(env, agent, seed)
    recorder = Recorder(env.world)
    recorder.start(steps[0].state)
    for tr in steps[1:]:
        recorder.add(tr.state, tr.step)
        if tr.done[0]:
            break
    layout = tuple(Target((float(x), float(y))) for x, y in steps[0].state.targets[0])
    found = int(steps[-1].state.detected[0].sum())
    print(f"{policy}, seed {seed}: {found} of {len(layout)} targets detected")
    return write_gif(dataclasses.replace(sc, targets=layout), recorder.trajectory(), out)


def sensing(
    policy: str,
    search: Search,
    episodes: int,
    seed: int = 1000,
    trust_model: bool = False,
    scenario: str | Path | Scenario | None = None,
) -> dict[str, float]:
    """Targets per episode (seeds ``seed`` ..): detected, sensed and not detected, never sensed
    (a target is sensed when some robot's centre comes within the sensing range of it)."""
    sc, env, agent = _policy_env(policy, search, trust_model, scenario)
    counts = np.zeros(3)
    for e in range(episodes):
        steps = rollout(env, agent, seed + e)  # one copy: it stops at the episode's end
        x = np.stack([tr.state.x[0] for tr in steps])  # (T + 1, N, 2)
        targets = steps[0].state.targets[0]
        near = np.linalg.norm(x[:, :, None] - targets, axis=-1).min(axis=(0, 1)) <= sc.sensing.range
        found = steps[-1].state.detected[0]
        counts += (found.sum(), (near & ~found).sum(), (~near & ~found).sum())
    detected, sensed, never = (counts / episodes).tolist()
    return {"detected": detected, "sensed_not_detected": sensed, "never_sensed": never}


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the command line: write the figure or the animation, or print the sensing counts."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.search_memory", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    fig = sub.add_parser("figure", help="the learning curves against the baselines")
    fig.add_argument("--curve", action="append", default=[], metavar="LABEL=PROGRESS_CSV")
    fig.add_argument("--line", action="append", default=[], metavar="LABEL=EVALUATION_JSON")
    fig.add_argument("--out", type=Path, required=True)
    run = argparse.ArgumentParser(add_help=False)  # a policy's episodes: gif and sensing
    run.add_argument("--policy", required=True)
    run.add_argument("--scenario", help="default: the trained policy's, else search")
    run.add_argument("--coverage-memory", type=int, default=0, metavar="K")
    run.add_argument("--seed", type=int, default=1000)
    run.add_argument("--trust-model", action="store_true")
    anim = sub.add_parser("gif", parents=[run], help="one episode of a policy on a random layout")
    anim.add_argument("--out", type=Path, required=True)
    where = sub.add_parser(
        "sensing", parents=[run], help="targets detected, sensed only, never sensed"
    )
    where.add_argument("--randomize-targets", action="store_true")
    where.add_argument("--episodes", type=int, default=20)
    args = p.parse_args(argv)
    if args.command == "sensing":
        search = Search(args.coverage_memory, randomize_targets=args.randomize_targets)
        found = sensing(
            args.policy, search, args.episodes, args.seed, args.trust_model, args.scenario
        )
        print(json.dumps({k: round(v, 3) for k, v in found.items()}))
        return 0
    if args.command == "figure":
        path = args.out
        figure(_pairs(args.curve, "--curve"), _pairs(args.line, "--line")).savefig(path, dpi=100)
    else:
        search = Search(args.coverage_memory, randomize_targets=True)
        path = gif(args.policy, search, args.seed, args.out, args.trust_model, args.scenario)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
