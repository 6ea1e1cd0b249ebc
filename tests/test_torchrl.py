"""TorchRL wraps the PettingZoo env (numeric infos) and rolls out a whole episode."""

import warnings

import pytest

torchrl_pettingzoo = pytest.importorskip("torchrl.envs.libs.pettingzoo")

from torchrl.envs.utils import check_env_specs

import splitcbf_env


def test_torchrl_pettingzoo_wrapper_checks_and_rolls_out_an_episode():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = torchrl_pettingzoo.PettingZooWrapper(
            env=splitcbf_env.parallel_env(scenario="paper_s2"),
            group_map=None,
            use_mask=False,
            done_on_any=False,
            categorical_actions=False,
            seed=0,
        )
    check_env_specs(env)
    td = env.rollout(max_steps=1000)
    assert td["next", "done"][-1].all() and not td["next", "done"][:-1].any()
    assert td["next", "robot", "info", "filter_status"].shape[-1:] == (5,)
