"""TorchRL wraps the PettingZoo env (numeric infos, bounded state) and rolls out whole episodes,
also through robot failures."""

import warnings

import pytest

torchrl_pettingzoo = pytest.importorskip("torchrl.envs.libs.pettingzoo")

from torchrl.data import Bounded
from torchrl.envs.utils import check_env_specs

import splitcbf_env
from splitcbf_env.core.observations import ObservationConfig

SEARCH = {"observation": ObservationConfig(coverage_memory=3), "randomize_targets": True}
"""The search options (docs/model.md §9.5): the uncovered-cell slots and random layouts."""


@pytest.mark.parametrize(
    ("scenario", "options"),
    [
        ("paper_s2", {}),
        ("search", SEARCH),
        ("corridor", {"observation": ObservationConfig(lidar_rays=8)}),
        ("paper_s1_double", {}),
    ],
    ids=["paper_s2", "search", "corridor_lidar", "paper_s1_double"],
)
def test_torchrl_pettingzoo_wrapper_checks_and_rolls_out_an_episode(scenario, options):
    pz = splitcbf_env.parallel_env(scenario=scenario, **options)
    robots = len(pz.possible_agents)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = torchrl_pettingzoo.PettingZooWrapper(
            env=pz,
            group_map=None,
            use_mask=False,
            done_on_any=False,
            categorical_actions=False,
            seed=0,
            return_state=True,
        )
    check_env_specs(env)
    assert env.observation_spec["robot", "observation"].shape[-1] == pz.core.obs_dim
    state = env.observation_spec["state"]  # from the env's state_space: bounded, not unbounded
    assert isinstance(state, Bounded) and state.shape == (robots * pz.core.obs_dim,)
    assert state.space.low.min() == -1.0 and state.space.high.max() == 1.0
    td = env.rollout(max_steps=1000)
    assert td["next", "done"][-1].all() and not td["next", "done"][:-1].any()
    assert td["next", "robot", "info", "filter_status"].shape[-1:] == (robots,)


@pytest.mark.parametrize("kwargs", [{"scenario": "failure"}, {"failure_rate": 0.5}])
def test_torchrl_runs_through_failures_with_a_mask(kwargs):
    """TorchRL sends an action for every agent, failed ones too: the env ignores those."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = torchrl_pettingzoo.PettingZooWrapper(
            env=splitcbf_env.parallel_env(max_cycles=150, **kwargs),
            group_map=None,
            use_mask=True,
            done_on_any=False,
            categorical_actions=False,
            seed=0,
        )
    td = env.rollout(max_steps=1000)
    assert td.batch_size == (150,) and td["next", "done"][-1].all()
    mask = td["next", "robot", "mask"][:-1]
    assert mask[0].all() and not mask[-1].all()  # a robot failed and left mid-episode


def test_without_a_mask_an_episode_ends_when_a_robot_fails():
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = torchrl_pettingzoo.PettingZooWrapper(
            env=splitcbf_env.parallel_env("failure"), use_mask=False, seed=0
        )
    td = env.rollout(max_steps=1000)  # TorchRL's default done_on_any: robot_1 fails at t = 5
    assert td.batch_size == (100,) and td["next", "done"][-1].all()
