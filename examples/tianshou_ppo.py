"""Tianshou PPO on the Gymnasium joint-control view: one policy moves every robot.

``splitcbf_env.gym_env("failure")`` is a ``gymnasium.Env`` whose action is all robots' actions
as one ``Box`` (a failed robot's entries are ignored; README, "Gymnasium"), so Tianshou's
single-agent PPO runs on it unchanged: Gaussian actor and critic MLPs, two envs in a
``DummyVectorEnv``. ``--tiny`` collects 64 steps and updates once (what the tests run)
Run times, each measured once under load from other jobs on the 2-core project machine: 88 s
for the default budget (load average near 3), 206 s for ``--tiny`` (load average near 14)::

    python examples/tianshou_ppo.py --epochs 5
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from tianshou.algorithm import PPO
from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
from tianshou.algorithm.optim import AdamOptimizerFactory
from tianshou.data import Collector, VectorReplayBuffer
from tianshou.env import DummyVectorEnv
from tianshou.trainer import OnPolicyTrainerParams
from tianshou.utils.net.common import Net
from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic

import splitcbf_env


def make_env() -> splitcbf_env.gym_env:
    """``failure`` (robot 1 stops at 5 s), starts randomized within 20."""
    return splitcbf_env.gym_env("failure", randomize=20.0)


def main(argv: list[str] | None = None) -> float:
    """Train; return (and print) the return of one deterministic evaluation episode."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000, help="env steps per epoch")
    parser.add_argument("--tiny", action="store_true", help="one epoch of 64 env steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    epochs, steps = (1, 64) if args.tiny else (args.epochs, args.steps)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    env = make_env()
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    envs = DummyVectorEnv([make_env, make_env])
    envs.seed(args.seed)

    def body() -> Net:
        return Net(state_shape=obs_dim, hidden_sizes=(64, 64), activation=torch.nn.Tanh)

    # unbounded mean; the policy clips its samples to the action space (Tianshou's defaults)
    actor = ContinuousActorProbabilistic(
        preprocess_net=body(), action_shape=act_dim, unbounded=True
    )
    policy = ProbabilisticActorPolicy(
        actor=actor,
        dist_fn=lambda loc_scale: torch.distributions.Independent(
            torch.distributions.Normal(*loc_scale), 1
        ),
        action_space=env.action_space,
        deterministic_eval=True,
    )
    algorithm = PPO(
        policy=policy,
        critic=ContinuousCritic(preprocess_net=body()),
        optim=AdamOptimizerFactory(lr=3e-4),
    )
    collector = Collector(algorithm, envs, VectorReplayBuffer(steps, len(envs)))
    collector.reset()
    algorithm.run_training(
        OnPolicyTrainerParams(
            training_collector=collector,
            max_epochs=epochs,
            epoch_num_steps=steps,
            collection_step_num_env_steps=steps,
            batch_size=64,
            test_collector=None,
            verbose=False,
            show_progress=False,
        )
    )
    algorithm.eval()
    obs, _ = env.reset(seed=1000)
    total, done = 0.0, False
    with torch.no_grad():
        while not done:
            act = policy.compute_action(obs.astype(np.float32))
            obs, reward, terminated, truncated, _ = env.step(act)
            total, done = total + reward, terminated or truncated
    print(f"trained {epochs * steps} env steps; evaluation return {total:.2f}")
    return total


if __name__ == "__main__":
    main()
