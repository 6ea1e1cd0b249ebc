"""SB3 PPO through SuperSuit's PettingZoo conversion (parameter sharing), then one evaluation.

``splitcbf_env.training.supersuit_bridge.supersuit_vec_env`` is SuperSuit's
``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` with the two fixes SB3 needs
(``seed()`` and ``TimeLimit.truncated``; README, "SB3 through SuperSuit"). SuperSuit's conversion
needs agents that never leave, so this runs ``paper_s2`` without failures; with failures use
``splitcbf_env.make_vec_env``, which keeps a failed robot's slot (README, client notes).
``--tiny`` runs one short rollout (what the tests run)
Run times, each measured once under load from other jobs on the 2-core project machine: 49 s
for the default budget (load average near 3), 134 s for ``--tiny`` (load average near 14)::

    python examples/supersuit_sb3.py --timesteps 20000
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from stable_baselines3 import PPO

import splitcbf_env
from splitcbf_env.training.supersuit_bridge import supersuit_vec_env


def make_env() -> splitcbf_env.parallel_env:
    """``paper_s2`` (5 robots), starts randomized within 20, 200 steps an episode."""
    return splitcbf_env.parallel_env("paper_s2", randomize=20.0, max_cycles=200)


def main(argv: list[str] | None = None) -> float:
    """Train, then return (and print) the mean per-robot return of one deterministic episode."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=20_000, help="robot-steps")
    parser.add_argument("--tiny", action="store_true", help="one rollout of 32 steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    n_steps = 32 if args.tiny else 256
    venv = supersuit_vec_env(make_env, num_envs=2)  # 2 copies x 5 robots = 10 sub-envs
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=160, seed=args.seed, device="cpu")
    model.learn(n_steps * venv.num_envs if args.tiny else args.timesteps)
    env = make_env()
    obs, _ = env.reset(seed=1000)
    total = 0.0
    while env.agents:
        actions = {a: model.predict(o, deterministic=True)[0] for a, o in obs.items()}
        obs, rewards, *_ = env.step(actions)
        total += float(np.mean(list(rewards.values())))
    print(f"trained {model.num_timesteps} robot-steps; evaluation return per robot {total:.2f}")
    return total


if __name__ == "__main__":
    main()
