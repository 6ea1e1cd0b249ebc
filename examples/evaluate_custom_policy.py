"""Evaluate your own policy class through the safety filter, with the metrics of `splitcbf evaluate`.

A policy maps observations ``(B, N, D)`` (and the numeric infos) to actions ``(B, N, 2)`` and has
``reset(seed)``. This one, in ``velocity`` action mode, heads at full speed for the nearest target
it senses and otherwise for the nearest pending task, reading the observation by field name; the
filter keeps every deadline, collision and connectivity row (docs/model.md §5-6), so the policy
itself never has to.

It runs the policy and the pure CBF baseline on the same seeded starts (episode e: seed S + e)
through the one rollout loop, and prints the same table as ``splitcbf evaluate``. The same class
runs from the command line: ``splitcbf evaluate --policy evaluate_custom_policy:TargetSeeker
--action-mode velocity`` (with this folder on PYTHONPATH). 57 s, measured once under load (load
average near 8) on the 2-core project machine::

    python examples/evaluate_custom_policy.py --episodes 5
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

import numpy as np

from splitcbf_env import BatchedEnv
from splitcbf_env.agents import EnvPolicy, rollout
from splitcbf_env.agents.nearest import unit_towards_nearest
from splitcbf_env.training.evaluate import episode_metrics, evaluate, format_table, summarize


class TargetSeeker(EnvPolicy):
    """Full speed to the nearest sensed, undetected target; else to the nearest pending task."""

    def __call__(self, obs: np.ndarray, info: Mapping[str, Any]) -> np.ndarray:
        """A unit velocity (in units of v_max) per robot ``(B, N, 2)``."""
        obs = np.asarray(obs, dtype=np.float64)
        lay = self.layout
        target = unit_towards_nearest(
            lay.group(obs, "targets")[..., :2], lay.field(obs, "targets", "present") > 0.5
        )
        task = unit_towards_nearest(
            lay.group(obs, "tasks")[..., :2], lay.field(obs, "tasks", "satisfied") < 0.5
        )
        sees = np.any(lay.field(obs, "targets", "present") > 0.5, axis=-1, keepdims=True)
        return np.where(sees, target, task)


def main() -> None:
    """Evaluate TargetSeeker and the CBF baseline on the same seeds and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="search", help="built-in name or TOML file")
    parser.add_argument("--episodes", type=int, default=5, help="episodes per policy")
    parser.add_argument("--seed", type=int, default=1000, help="episode e uses seed + e")
    parser.add_argument("--randomize", type=float, default=30.0, help="start perturbation")
    args = parser.parse_args()

    env = BatchedEnv(args.scenario, action_mode="velocity", randomize=args.randomize)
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
