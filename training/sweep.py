"""``splitcbf sweep``: Monte-Carlo safety evaluation with exact confidence bounds.

Episode ``e`` (of ``episodes``) uses seed ``s = seed + e``: on a scenario family it runs the
family's scenario ``s`` (:data:`FAMILIES`), on a scenario (built-in or TOML) the scenario with
its starts randomized by ``randomize`` from seed ``s``; the policy (default: the pure CBF
baseline) is reset with ``s`` too. Per episode it counts every event of :data:`EVENTS`
(:func:`episode_events`); over the sweep it reports, per event, the number of episodes in which
it occurred, their rate and the exact one-sided Clopper-Pearson 95% upper confidence bound on
the per-episode probability (:func:`clopper_pearson_upper`): with no event in n episodes the
bound is ``1 - 0.05 ** (1 / n)`` (3.0e-5 for n = 100,000).

A family seed whose scenario fails validation is left out of the statistics and listed in
``invalid_scenarios`` (no built-in family has one on seeds 0-1999).
Episodes run in this process (``workers`` = 1) or as Ray tasks; each finished episode is appended
to ``OUT/episodes.jsonl`` at once, so ``resume`` skips the episodes already there after a kill.
``OUT/sweep.json`` holds the settings and the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env import families
from splitcbf_env.agents import make_policy, rollout
from splitcbf_env.cli import add_backend_arg
from splitcbf_env.config import Scenario, ScenarioError, check_randomize, load_scenario
from splitcbf_env.core.world import serving
from splitcbf_env.envs.batched import BatchedEnv, Transition
from splitcbf_env.errors import UsageError, checked_float, scenario_name
from splitcbf_env.outputs import (
    RunFolder,
    add_out_args,
    atomic_write_json,
    atomic_write_text,
    default_folder,
    fresh_folder,
    read_json,
)
from splitcbf_env.safety.problem import FilterStatus
from splitcbf_env.safety.qp_backend import POLYGON_ERROR

from .distributed import run_jobs
from .evaluate import add_episodes_args, add_ray_args, add_trust_args, policy_settings
from .search_options import add_search_args

__all__ = [
    "EVENTS",
    "FAMILIES",
    "INVARIANT_TOL",
    "SweepJob",
    "clopper_pearson_upper",
    "episode_events",
    "run_sweep_episode",
    "summarize_events",
    "sweep",
]

FAMILIES: dict[str, Callable[[int], Scenario]] = {
    "unblocked": families.unblocked,
    "blocked": families.blocked,
    "failure": families.failure,
}
"""Seeded scenario families: name -> generator of scenario ``seed``."""

EVENTS = {
    "collision": "robot-steps in contact with a teammate",
    "obstacle_overlap": "robot-steps overlapping an obstacle",
    "missed_deadline": "tasks missed",
    "early_warning": "tasks that got an early warning (nobody can make it)",
    "relaxed_step": "steps in which a filter relaxed a row",
    "qp_failure": "robot-steps answered by the fallback solver (status fallback)",
    "invariant_break": "steps breaking sum alpha (+ held) = 1, 0 <= alpha <= 1 or |u| <= v_max",
}
"""Event -> what its per-episode count counts (docs/model.md §8)."""

INVARIANT_TOL = 1e-9
"""Tolerance of the alpha invariants (sum over serving robots, bounds) and of |u| / v_max."""


def clopper_pearson_upper(k: int, n: int, confidence: float = 0.95) -> float:
    """Exact one-sided upper bound on a probability after ``k`` events in ``n`` trials."""
    from scipy.stats import beta

    if not 0 <= k <= n or n < 1:
        raise ValueError(f"need 0 <= k <= n and n >= 1, got k={k}, n={n}")
    return 1.0 if k == n else float(beta.ppf(confidence, k + 1, n - k))


def _speed_tolerance(backend: str) -> float:
    """How far |u| may exceed v_max (relative): the 128-gon's error with qpsolvers."""
    return POLYGON_ERROR + INVARIANT_TOL if backend == "qpsolvers" else INVARIANT_TOL


def _contacts(tr: Transition) -> tuple[int, int]:
    """Robot-robot and robot-obstacle contacts of copy 0 in a step's transition."""
    ev = tr.step
    if ev is None:
        raise ValueError("episode_events needs the transitions of steps, not of a reset")
    return int(np.sum(ev.robot_collision[0])), int(np.sum(ev.obstacle_collision[0]))


def episode_events(steps: list[Transition], v_max: np.ndarray, backend: str) -> dict[str, int]:
    """Counts of every event of :data:`EVENTS` in copy 0's episode (a rollout, reset first).

    The contacts come from the compiled step's outputs (``Transition.step``).
    """
    moves = steps[1:]
    status = np.stack([tr.info["filter_status"][0] for tr in moves])
    contacts = np.array([_contacts(tr) for tr in moves]).reshape(-1, 2)
    robot, obstacle = (int(n) for n in contacts.sum(axis=0))
    warned = np.any(np.stack([tr.state.warning[0] for tr in moves]), axis=0)
    speed_limit = v_max * (1.0 + _speed_tolerance(backend))
    breaks = 0
    for tr in moves:
        st = tr.state
        can_serve = np.any(serving(st, st.h)[0], axis=-1)
        alpha = st.alpha[0]
        total = np.sum(alpha + st.held[0], axis=-1)  # held: shares nobody heard (§9.2)
        bad_sum = np.any(np.abs(total - 1.0)[can_serve] > INVARIANT_TOL)
        bad_range = np.any((alpha < -INVARIANT_TOL) | (alpha > 1.0 + INVARIANT_TOL))
        bad_speed = np.any(np.linalg.norm(tr.info["u_safe"][0], axis=-1) > speed_limit)
        breaks += int(bad_sum or bad_range or bad_speed)
    return {
        "collision": robot,
        "obstacle_overlap": obstacle,
        "missed_deadline": int(np.sum(moves[-1].state.missed[0])),
        "early_warning": int(np.sum(warned)),
        "relaxed_step": int(np.sum(np.any(status == FilterStatus.RELAXED, axis=-1))),
        "qp_failure": int(np.sum(status == FilterStatus.FALLBACK)),
        "invariant_break": breaks,
    }


@dataclass(frozen=True, slots=True)
class SweepJob:
    """One sweep episode: a family (generated from ``seed``) or a scenario, and the policy."""

    episode: int
    seed: int
    policy: str
    action_mode: str
    backend: str
    randomize: float
    family: str | None = None
    scenario: Scenario | None = None
    trust_model: bool = False
    randomize_targets: bool = False


def run_sweep_episode(job: SweepJob) -> dict[str, Any]:
    """A fresh env and policy, one episode: its JSONL row (episode, seed, steps, events).

    A family seed whose generated scenario fails validation gives a row with ``invalid`` (the
    error) instead: it is left out of the statistics and listed in the report.
    """
    try:
        sc = FAMILIES[job.family](job.seed) if job.family is not None else job.scenario
    except ScenarioError as exc:
        return {"episode": job.episode, "seed": job.seed, "invalid": str(exc)}
    assert sc is not None
    env = BatchedEnv(
        sc,
        1,
        action_mode=job.action_mode,
        backend=job.backend,
        randomize=job.randomize,
        randomize_targets=job.randomize_targets,
    )
    steps = rollout(env, make_policy(job.policy, env, job.trust_model), job.seed)
    return {
        "episode": job.episode,
        "seed": job.seed,
        "scenario": sc.name,
        "steps": len(steps) - 1,
        "events": episode_events(steps, env.world.v_max, job.backend),
    }


def summarize_events(rows: Sequence[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per event: episodes with it (count), their rate, the 95% upper bound, and the total."""
    n = len(rows)
    out = {}
    for event in EVENTS:
        counts = [row["events"][event] for row in rows]
        k = sum(1 for c in counts if c > 0)
        out[event] = {
            "episodes": k,
            "rate": k / n,
            "upper95": clopper_pearson_upper(k, n),
            "total": int(sum(counts)),
        }
    return out


def format_events(summary: dict[str, dict[str, float]], n: int) -> str:
    """The table: one line per event."""
    lines = [
        f"{'event':16s}{'episodes':>10s}{'rate':>12s}{'95% upper':>12s}{'total':>10s}  (n={n})"
    ]
    for event, s in summary.items():
        lines.append(
            f"{event:16s}{s['episodes']:>10d}{s['rate']:>12.3g}{s['upper95']:>12.3g}"
            f"{s['total']:>10d}"
        )
    return "\n".join(lines)


def _read_done(path: Path) -> dict[int, dict[str, Any]]:
    """Finished episodes of a JSONL file; a last line cut short by a kill is dropped (and said).

    Any other line that is no episode row is a :class:`UsageError` naming it.
    """
    lines = path.read_text().splitlines() if path.is_file() else []
    done = {}
    for n, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
            done[int(row["episode"])] = row
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            if n < len(lines):
                raise UsageError(f"{path}: line {n} is not an episode's JSON row") from None
            print(f"--resume: dropped the last line of {path} (cut short by a kill)")
    return done


def sweep(
    policy: str = "cbf",
    family: str | None = None,
    scenario: str | Path | Scenario | None = None,
    episodes: int = 100,
    seed: int = 0,
    out: Path | None = None,
    workers: int = 1,
    address: str | None = None,
    randomize: float | None = None,
    backend: str = "exact",
    resume: bool = False,
    quiet: bool = False,
    trust_model: bool = False,
    randomize_targets: bool = False,
) -> dict[str, Any]:
    """Run the sweep (see the module docstring); return ``sweep.json``'s content.

    ``out`` None: a fresh ``runs/sweep/<family or scenario>`` folder (``-2``, ... if it exists);
    ``trust_model`` allows a policy model whose loading runs code (``--trust-model``);
    ``randomize_targets`` draws every episode's targets from its seed (docs/model.md §9.5).
    """
    from tqdm import tqdm

    if (family is None) == (scenario is None):
        raise UsageError("sweep: give exactly one of --family and --scenario")
    if family is not None and family not in FAMILIES:
        raise UsageError(f"--family {family!r}: known families are {', '.join(FAMILIES)}")
    if episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {episodes}")
    first = FAMILIES[family](seed) if family is not None else load_scenario(scenario)  # type: ignore[arg-type]
    radius = 0.0 if family is not None and randomize is None else randomize
    sc, mode, radius = policy_settings(policy, first, None, radius, trust_model)
    settings = {
        "policy": policy,
        "family": family,
        "scenario": None if family is not None else sc.name,
        "episodes": episodes,
        "seed": seed,
        "randomize": radius,
        "action_mode": mode,
        "backend": backend,
        "randomize_targets": randomize_targets,
    }
    if out is None:
        out = fresh_folder(default_folder("sweep", family or sc.name))
    out.mkdir(parents=True, exist_ok=True)
    settings_file, rows_file = out / "sweep.json", out / "episodes.jsonl"
    done: dict[int, dict[str, Any]] = {}
    if resume and settings_file.is_file():
        before = read_json(settings_file)["settings"]
        changed = [k for k in settings if k != "episodes" and before.get(k) != settings[k]]
        if changed:
            raise UsageError(
                f"--resume: {out} holds a sweep with other settings ({changed[0]}: "
                f"{before.get(changed[0])!r}, now {settings[changed[0]]!r})"
            )
        done = {e: row for e, row in _read_done(rows_file).items() if e < episodes}
    # keep only complete rows: a line cut short by a kill must not swallow the next one
    atomic_write_text(rows_file, "".join(json.dumps(row) + "\n" for row in done.values()))
    atomic_write_json(settings_file, {"settings": settings})
    jobs = [
        SweepJob(
            e,
            seed + e,
            policy,
            mode,
            backend,
            radius,
            family,
            None if family else sc,
            trust_model,
            randomize_targets,
        )
        for e in range(episodes)
        if e not in done
    ]
    bar = tqdm(total=episodes, initial=len(done), unit="episode", disable=quiet, file=sys.stderr)
    with rows_file.open("a") as f:

        def record(_: int, row: dict[str, Any]) -> None:
            f.write(json.dumps(row) + "\n")
            f.flush()
            done[row["episode"]] = row
            bar.update(1)

        run_jobs(run_sweep_episode, jobs, workers, address, on_result=record)
    bar.close()
    rows = [done[e] for e in range(episodes) if "invalid" not in done[e]]
    invalid = {done[e]["seed"]: done[e]["invalid"] for e in range(episodes) if "invalid" in done[e]}
    if not rows:
        raise UsageError(f"sweep: no valid scenario among {episodes} episodes: {invalid}")
    report = {
        "settings": settings,
        "events": EVENTS,
        "episodes": len(rows),
        "invalid_scenarios": invalid,
        "summary": summarize_events(rows),
    }
    atomic_write_json(settings_file, report)
    return report


def add_sweep_args(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf sweep``."""
    p.add_argument("--policy", default="cbf", help="a policy spec, as for evaluate (default cbf)")
    p.add_argument(
        "--family",
        choices=list(FAMILIES),
        default=None,
        help="a seeded scenario family (episode e: scenario seed + e)",
    )
    p.add_argument(
        "--scenario", type=scenario_name, default=None, help="or a built-in name or TOML file"
    )
    p.add_argument(
        "--randomize",
        type=checked_float(check_randomize),
        default=None,
        help="start perturbation radius (default 0 on a family, 30 on a scenario)",
    )
    add_episodes_args(p, episodes=100, seed=0)
    add_backend_arg(p)
    add_out_args(p, "runs/sweep/<family or scenario>")
    p.add_argument(
        "--resume", action="store_true", help="continue the sweep in OUT: skip its episodes"
    )
    add_trust_args(p)
    add_search_args(p, memory=False)
    add_ray_args(p)
    return p


def run_sweep(args: argparse.Namespace) -> int:
    """Run a parsed ``sweep`` command (in a :class:`~splitcbf_env.outputs.RunFolder`)."""
    sc = None if args.scenario is None else load_scenario(args.scenario)
    folder = RunFolder.of_command(args, "sweep", sc, args.family or "")
    with folder as run:
        report = sweep(
            args.policy,
            args.family,
            sc,
            args.episodes,
            args.seed,
            run.path,
            args.workers,
            args.address,
            args.randomize,
            args.backend,
            args.resume,
            args.quiet,
            args.trust_model,
            args.randomize_targets,
        )
    print(format_events(report["summary"], report["episodes"]))
    for seed, error in report["invalid_scenarios"].items():
        print(f"left out: seed {seed} generates an invalid scenario ({error})")
    print(
        f"wrote {run.path / 'sweep.json'}, {run.path / 'episodes.jsonl'}, {run.path / 'run.json'}"
    )
    return 0
