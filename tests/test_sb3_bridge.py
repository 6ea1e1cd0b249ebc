"""SuperSuit + stable-baselines3 over the env: seeding works and runs are reproducible."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("supersuit")

import torch
from stable_baselines3 import PPO

import splitcbf_env
from splitcbf_env.training.supersuit_bridge import supersuit_vec_env


def make():
    return splitcbf_env.parallel_env("paper_s2", max_cycles=40, randomize=10.0)


def train(seed):
    torch.set_num_threads(1)
    venv = supersuit_vec_env(make, num_envs=2)
    model = PPO(
        "MlpPolicy", venv, seed=seed, n_steps=32, batch_size=64, n_epochs=2, device="cpu", verbose=0
    )
    model.learn(total_timesteps=640)
    return {k: v.detach().clone() for k, v in model.policy.state_dict().items()}


def test_ppo_with_seed_trains_and_is_reproducible():
    a, b, c = train(0), train(0), train(1)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_seed_reaches_sub_envs_and_truncation_is_marked():
    venv = supersuit_vec_env(make, num_envs=2)
    assert venv.num_envs == 2 * 5  # every robot of every copy is a sub-environment
    venv.seed(3)
    first = venv.reset()
    venv.seed(3)
    again = venv.reset()
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first[:5], first[5:])  # copies get different seeds
    for _ in range(40):
        _, _, dones, infos = venv.step(np.zeros((10, 2), np.float32))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)


@pytest.mark.parametrize("kwargs", [{"scenario": "failure"}, {"failure_rate": 0.05}])
def test_black_death_runs_through_failures(kwargs):
    """SuperSuit's black death feeds zeros for a failed robot; its actions never reach the env.

    (SuperSuit 3.11's ``black_death_v3`` never ends an episode: it tests ``term & trunc``.)
    """
    import supersuit as ss

    venv = supersuit_vec_env(lambda: ss.black_death_v3(splitcbf_env.parallel_env(**kwargs)), 2)
    venv.seed(0)
    venv.reset()
    for _ in range(120):
        obs, rewards, _, _ = venv.step(np.full((venv.num_envs, 2), 0.5, np.float32))
    dead = ~obs.any(axis=1)
    assert dead.any() and not dead.all() and np.all(rewards[dead] == 0.0)
