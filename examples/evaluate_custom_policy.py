"""Evaluate your own policy class through the safety filter, with the metrics of `splitcbf evaluate`.

A policy is any object with ``policy(observations, infos) -> actions`` (dicts keyed by agent) and
``reset(seed)``. This one, in ``velocity`` action mode, heads at full speed for the nearest target
it senses and otherwise for the nearest pending task; the filter keeps every deadline, collision
and connectivity row (docs/model.md §5-6), so the policy itself never has to.

It runs the policy and the pure CBF baseline on the same seeded starts (episode e: seed S + e),
computes the per-episode metrics with ``splitcbf_env.training.evaluate.episode_metrics`` and prints
the same table as ``splitcbf evaluate``. About 20 s on 2 cores::

    python examples/evaluate_custom_policy.py --episodes 5
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

import splitcbf_env
from splitcbf_env.agents import rollout
from splitcbf_env.core.observations import observation_slices
from splitcbf_env.training.evaluate import episode_metrics, evaluate, format_table, summarize


class TargetSeeker:
    """Full speed to the nearest sensed, undetected target; else to the nearest pending task."""

    def __init__(self, env: Any) -> None:
        """Read the observation layout (slot offsets) of ``env``."""
        base = env.unwrapped
        slices = observation_slices(base.world, base.obs_config)
        self.tasks, self.targets = slices["tasks"], slices["targets"]
        self.n_tasks = base.world.n_tasks

    def reset(self, seed: int | None = None) -> None:
        """Deterministic: nothing to reseed."""
        del seed

    def __call__(
        self, observations: dict[str, np.ndarray], infos: dict[str, dict[str, Any]]
    ) -> dict[str, np.ndarray]:
        """A unit velocity (in units of v_max) per agent."""
        return {agent: self.heading(obs) for agent, obs in observations.items()}

    def heading(self, obs: np.ndarray) -> np.ndarray:
        """Towards the nearest sensed target (slots are sorted nearest first), else a task."""
        targets = np.asarray(obs[self.targets], dtype=np.float64).reshape(-1, 3)
        tasks = np.asarray(obs[self.tasks], dtype=np.float64).reshape(self.n_tasks, 6)
        goals = [*targets[targets[:, 2] > 0.5, :2], *tasks[tasks[:, 4] < 0.5, :2], np.zeros(2)]
        norm = float(np.linalg.norm(goals[0]))
        return goals[0] / norm if norm > 0.0 else np.zeros(2)


def main() -> None:
    """Evaluate TargetSeeker and the CBF baseline on the same seeds and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="search", help="built-in name or TOML file")
    parser.add_argument("--episodes", type=int, default=5, help="episodes per policy")
    parser.add_argument("--seed", type=int, default=1000, help="episode e uses seed + e")
    parser.add_argument("--randomize", type=float, default=30.0, help="start perturbation")
    args = parser.parse_args()

    env = splitcbf_env.parallel_env(args.scenario, action_mode="velocity", randomize=args.randomize)
    policy = TargetSeeker(env)
    rows = [
        episode_metrics(rollout(env, policy, seed=args.seed + e), env.world.dt, env.world.v_max)
        for e in range(args.episodes)
    ]
    mine = {"episodes": args.episodes, "per_episode": rows, "summary": summarize(rows)}
    cbf = evaluate(args.scenario, "cbf", args.episodes, args.seed, randomize=args.randomize)
    print(format_table([mine, cbf], ["TargetSeeker + filter", "pure CBF baseline"]))


if __name__ == "__main__":
    main()
