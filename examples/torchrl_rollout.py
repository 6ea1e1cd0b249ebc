"""TorchRL over the PettingZoo env: check the specs and roll out one episode.

Run: ``python examples/torchrl_rollout.py`` (needs torchrl, in the test extra). The infos are
numbers only, so TorchRL builds tensors from every key (docs: README, "Infos").
"""

import warnings

from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import splitcbf_env

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
    env = PettingZooWrapper(
        env=splitcbf_env.parallel_env(scenario="paper_s2"),
        group_map=None,  # one group per agent name prefix: "robot" (5 agents)
        use_mask=False,
        done_on_any=False,
        categorical_actions=False,
        seed=0,
    )
check_env_specs(env)
td = env.rollout(max_steps=1000)  # random actions until the episode ends
info = td["next", "robot", "info"]
print(f"{td.batch_size[0]} steps; filter status of the last step: {info['filter_status'][-1]}")
print(
    f"deadline met: {bool(info['tasks_satisfied'][-1].all())}, collisions: {int(info['collision'].sum())}"
)
