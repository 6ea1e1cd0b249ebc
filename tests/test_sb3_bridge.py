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
