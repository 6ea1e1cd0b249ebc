"""MAPPO in TorchRL over the PettingZoo env: shared decentralised actor, centralised critic.

The env is wrapped as it is (``PettingZooWrapper``, one group ``robot``; the infos are numbers
only, so TorchRL builds tensors from them). The actor is a ``MultiAgentMLP`` with shared
parameters reading each robot's own observation (a tanh-Gaussian in [-1, 1]); the critic a
centralised ``MultiAgentMLP`` reading every observation (MAPPO); ``ClipPPOLoss`` with GAE,
as TorchRL's multi-agent PPO tutorial. Scenario ``failure`` (robot 1 stops at 5 s): with
``use_mask=True`` TorchRL masks the failed robot out (its action is ignored, as the env does).
``--tiny`` runs one short iteration (what the tests run)
Run times, each measured once under load from other jobs on the 2-core project machine: 575 s
for the default budget (load average 3-10), 111 s for ``--tiny`` (load average near 14)::

    python examples/torchrl_mappo.py --iterations 10
"""

from __future__ import annotations

import argparse
import warnings

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import splitcbf_env

GROUP = "robot"


def make_env(seed: int) -> PettingZooWrapper:
    """``failure`` with randomized starts, as one TorchRL env with the group ``robot``."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return PettingZooWrapper(
            env=splitcbf_env.parallel_env("failure", randomize=20.0),
            group_map=None,
            use_mask=True,
            done_on_any=False,
            categorical_actions=False,
            seed=seed,
        )


def main(argv: list[str] | None = None) -> float:
    """Train; return (and print) the mean reward per robot-step of the last batch."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--frames", type=int, default=1000, help="env steps per iteration")
    parser.add_argument(
        "--tiny", action="store_true", help="one iteration of 120 env steps (past the failure)"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    iterations, frames = (1, 120) if args.tiny else (args.iterations, args.frames)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    env = make_env(args.seed)
    n = len(env.group_map[GROUP])
    obs_dim = env.observation_spec[GROUP, "observation"].shape[-1]

    def mlp(outputs: int, centralised: bool) -> MultiAgentMLP:
        return MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=outputs,
            n_agents=n,
            centralised=centralised,
            share_params=True,
            depth=2,
            num_cells=64,
            activation_class=nn.Tanh,
        )

    actor = ProbabilisticActor(
        TensorDictModule(
            nn.Sequential(mlp(4, centralised=False), NormalParamExtractor()),
            in_keys=[(GROUP, "observation")],
            out_keys=[(GROUP, "loc"), (GROUP, "scale")],
        ),
        spec=env.full_action_spec[GROUP, "action"],
        in_keys=[(GROUP, "loc"), (GROUP, "scale")],
        out_keys=[(GROUP, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"),
    )
    critic = TensorDictModule(
        mlp(1, centralised=True),
        in_keys=[(GROUP, "observation")],
        out_keys=[(GROUP, "state_value")],
    )
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, entropy_coeff=1e-3)
    loss.set_keys(
        reward=(GROUP, "reward"),
        action=(GROUP, "action"),
        sample_log_prob=(GROUP, "sample_log_prob"),
        value=(GROUP, "state_value"),
        done=(GROUP, "done"),
        terminated=(GROUP, "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames,
        total_frames=frames * iterations,
        device="cpu",
        auto_register_policy_transforms=False,  # the actor keeps no recurrent state
    )
    mean_reward = 0.0
    for i, batch in enumerate(collector):
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params, target_params=None)
        for _ in range(4):  # PPO epochs over the whole batch
            terms = loss(batch)
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            optim.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optim.step()
        collector.update_policy_weights_()
        mean_reward = float(batch["next", GROUP, "reward"].mean())
        print(f"iteration {i}: mean reward per robot-step {mean_reward:.4f}")
    collector.shutdown()
    return mean_reward


if __name__ == "__main__":
    main()
