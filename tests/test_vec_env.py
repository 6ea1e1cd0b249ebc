"""The vectorized env equals the PettingZoo env step for step, and behaves as an SB3 VecEnv."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.utils.env_checker import data_equivalence

import splitcbf_env
from splitcbf_env.agents import RandomPolicy
from splitcbf_env.core.observations import ObservationConfig


@pytest.mark.parametrize(
    "scenario", ["paper_s1", "paper_s2", "multi_task", "corridor", "paper_s1_double"]
)
@pytest.mark.parametrize("mode", ["coverage", "velocity"])
def test_vec_env_equals_pettingzoo_env(scenario, mode):
    _equal_to_pettingzoo(scenario, {"action_mode": mode})


def test_vec_env_equals_pettingzoo_env_with_coverage_memory_and_random_targets():
    memory = ObservationConfig(coverage_memory=3)
    _equal_to_pettingzoo("search", {"observation": memory, "randomize_targets": True})


def _equal_to_pettingzoo(scenario, extra):
    """The vec env's steps, resets and infos equal those of one PettingZoo env per copy."""
    copies, seed, cycles = 3, 11, 25
    options = {"randomize": 15.0, "max_cycles": cycles, **extra}
    vec = splitcbf_env.make_vec_env(scenario, copies, full_infos=True, **options)
    envs = [splitcbf_env.parallel_env(scenario, **options) for _ in range(copies)]
    vec.seed(seed)
    obs = vec.reset()
    starts = [env.reset(seed=seed + e) for e, env in enumerate(envs)]
    n = len(envs[0].possible_agents)
    for e, (o, infos) in enumerate(starts):
        for i, agent in enumerate(envs[0].possible_agents):
            np.testing.assert_array_equal(obs[e * n + i], o[agent])
            assert data_equivalence(vec.reset_infos[e * n + i], infos[agent], exact=True)
    rng = np.random.default_rng(0)
    for k in range(2 * cycles + 5):  # crosses two auto-resets
        actions = rng.uniform(-1.2, 1.2, (copies * n, 2)).astype(np.float32)
        obs, rew, dones, infos = vec.step(actions)
        for e, env in enumerate(envs):
            acts = {a: actions[e * n + i] for i, a in enumerate(env.possible_agents)}
            o, r, term, trunc, inf = env.step(acts)
            for i, agent in enumerate(env.possible_agents):
                j = e * n + i
                assert rew[j] == np.float32(r[agent])
                ended = term[agent] or trunc[agent]
                assert dones[j] == ended
                info = dict(infos[j])
                if ended:
                    np.testing.assert_array_equal(info.pop("terminal_observation"), o[agent])
                    assert info.pop("TimeLimit.truncated") == (trunc[agent] and not term[agent])
                else:
                    np.testing.assert_array_equal(obs[j], o[agent])
                assert data_equivalence(info, inf[agent], exact=True), (k, j)
            if not env.agents:
                o, _ = env.reset()
                for i, agent in enumerate(env.possible_agents):
                    np.testing.assert_array_equal(obs[e * n + i], o[agent])


def test_seed_reset_contract():
    vec = splitcbf_env.make_vec_env("paper_s2", 4, randomize=20.0)
    assert vec.num_envs == 20
    assert vec.seed(5) == [5, 6, 7, 8]
    a = vec.reset()
    vec.seed(5)
    b = vec.reset()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:5], a[5:10])


def test_truncation_and_sb3_keys():
    vec = splitcbf_env.make_vec_env("paper_s1", 2, max_cycles=5)
    vec.reset()
    for _ in range(4):
        _, _, dones, infos = vec.step(np.zeros((10, 2), np.float32))
        assert not dones.any() and infos[0] == {}
    _, _, dones, infos = vec.step(np.zeros((10, 2), np.float32))
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert infos[3]["terminal_observation"].shape == vec.observation_space.shape


def test_bad_actions_name_the_sub_env():
    vec = splitcbf_env.make_vec_env("paper_s1", 2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((10, 2), np.float32))
    vec.reset()
    act = np.zeros((10, 2))
    act[7, 1] = np.nan
    with pytest.raises(ValueError, match=r"robot_2 in copy 1"):
        vec.step(act)
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((9, 2)))
    with pytest.raises(ValueError, match="num_envs"):
        splitcbf_env.make_vec_env("paper_s1", 0)


def test_ppo_learns_on_the_vec_env():
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    weights = []
    for _ in range(2):
        vec = splitcbf_env.make_vec_env("paper_s2", 2, max_cycles=30, randomize=10.0)
        model = PPO("MlpPolicy", vec, seed=0, n_steps=32, batch_size=80, n_epochs=2, device="cpu")
        model.learn(640)
        weights.append(model.policy.state_dict())
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_random_policy_keeps_running(tmp_path):
    vec = splitcbf_env.make_vec_env("multi_task", 8, action_mode="velocity")
    vec.seed(0)
    vec.reset()
    policy = RandomPolicy(0)
    for _ in range(20):
        acts = policy(np.zeros((8, 6, 1)), {}).reshape(-1, 2)
        obs, rew, _dones, _ = vec.step(acts)
        assert obs.dtype == np.float32 and np.all(np.abs(obs) <= 1) and rew.shape == (48,)


def test_bad_seeds_and_actions_are_named():
    vec = splitcbf_env.make_vec_env("paper_s1", 2)
    for seed in (1.9, "3", True, -1):
        with pytest.raises(ValueError, match="seed"):
            vec.seed(seed)
    vec.reset()
    with pytest.raises(ValueError, match="not numeric"):
        vec.step(np.zeros((10, 2), complex))
    obs, *_ = vec.step(np.zeros((10, 2)))
    obs[:] = 7  # the caller's own array
    assert not np.any(vec.last.obs == 7)


def test_rgb_frames_for_sb3s_video_recorder(tmp_path):
    vec = splitcbf_env.make_vec_env("paper_s1", 2, render_mode="rgb_array")
    assert vec.render_mode == "rgb_array" and vec.metadata["render_fps"] == 20
    vec.reset()
    vec.step(np.full((10, 2), 0.5))
    images = vec.get_images()
    assert len(images) == 10 and images[0] is images[4] and images[0] is not images[5]
    assert images[0].dtype == np.uint8 and images[0].ndim == 3
    tiled = vec.render()
    assert tiled.shape[0] == 2 * images[0].shape[0]  # one frame per copy, not per robot
    with pytest.raises(ValueError, match="render_mode"):
        splitcbf_env.make_vec_env("paper_s1", render_mode="human")
    pytest.importorskip("moviepy")
    from stable_baselines3.common.vec_env import VecVideoRecorder

    recorder = VecVideoRecorder(vec, str(tmp_path), lambda step: step == 0, video_length=100)
    recorder.reset()
    recorder.step(np.zeros((10, 2), np.float32))
    assert recorder.recorded_frames[-1].shape == tiled.shape
    vec.close()
