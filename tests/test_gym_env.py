"""The Gymnasium joint-control env: the checkers, determinism, pickling, SB3, bad actions."""

import pickle
import subprocess
import sys
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence

import splitcbf_env
from splitcbf_env.envs.inputs import EnvInputError

SCENARIOS = ["paper_s1", "failure", "corridor", "paper_s1_double"]
# check_env's only remark on a directly constructed env (no gymnasium.make, so no spec)
ALLOWED_WARNINGS = ()


def _episode(env, seed, actions_seed=0):
    """Observations, rewards, flags and infos of a whole episode of seeded random actions."""
    rng = np.random.default_rng(actions_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, False, False, info)]
    while not (out[-1][2] or out[-1][3]):
        out.append(env.step(rng.uniform(-1.2, 1.2, env.action_space.shape)))
    return out


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_gymnasium_check_env_without_warnings(scenario):
    env = splitcbf_env.gym_env(scenario, randomize=10.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert [str(w.message) for w in caught if not str(w.message).startswith(ALLOWED_WARNINGS)] == []


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_sb3_check_env(scenario):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(splitcbf_env.gym_env(scenario), warn=True)


def test_spaces_and_views_match_the_pettingzoo_env():
    env = splitcbf_env.gym_env("paper_s1", randomize=20.0, max_cycles=40)
    par = splitcbf_env.parallel_env("paper_s1", randomize=20.0, max_cycles=40)
    n, d = par.core.n_robots, par.core.obs_dim
    assert env.observation_space.shape == (n * d,) and env.action_space.shape == (2 * n,)
    obs, info = env.reset(seed=4)
    par.reset(seed=4)
    np.testing.assert_array_equal(obs, par.state())
    rng = np.random.default_rng(1)
    while par.agents:
        action = rng.uniform(-1, 1, 2 * n)
        obs, reward, term, trunc, info = env.step(action)
        _, rewards, terms, truncs, infos = par.step(
            {a: action[2 * i : 2 * i + 2] for i, a in enumerate(par.possible_agents)}
        )
        np.testing.assert_array_equal(obs, par.state())
        assert reward == pytest.approx(np.mean(list(rewards.values())), abs=1e-12)
        assert (term, trunc) == (terms["robot_0"], truncs["robot_0"])
        for i, agent in enumerate(par.possible_agents):
            assert info.keys() == infos[agent].keys()
            for key, value in info.items():
                np.testing.assert_array_equal(value[i], infos[agent][key])
    assert trunc and obs.dtype == np.float32


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_whole_episode_is_deterministic_given_the_seed(scenario):
    options = {"randomize": 15.0, "failure_rate": 0.05}
    a = _episode(splitcbf_env.gym_env(scenario, **options), seed=7)
    b = _episode(splitcbf_env.gym_env(scenario, **options), seed=7)
    assert len(a) == len(b) > 1
    assert data_equivalence(a, b, exact=True)
    c = _episode(splitcbf_env.gym_env(scenario, **options), seed=8)
    assert not np.array_equal(a[0][0], c[0][0])


def test_failed_robots_actions_are_ignored():
    env = splitcbf_env.gym_env("failure")
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    actions = [rng.uniform(-1, 1, env.action_space.shape) for _ in range(200)]
    first = [env.step(a) for a in actions]
    failed = first[-1][4]["failed"]
    assert failed.any() and not failed.all()
    env.reset(seed=0)
    for a, (obs, reward, *_) in zip(actions, first, strict=True):
        other = a.reshape(-1, 2).copy()
        other[env.core.state.failed[0]] = rng.uniform(-1, 1, 2)  # a failed robot's entries
        o, r, *_ = env.step(other.reshape(-1))
        np.testing.assert_array_equal(o, obs)
        assert r == reward


def test_pickled_env_continues_identically():
    env = splitcbf_env.gym_env("failure", randomize=10.0)
    env.reset(seed=2)
    for _ in range(120):  # past the scheduled failure at 5 s
        env.step(np.full(env.action_space.shape, 0.3))
    copy = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(0)
    for _ in range(30):
        action = rng.uniform(-1, 1, env.action_space.shape)
        assert data_equivalence(env.step(action), copy.step(action), exact=True)


def test_bad_actions_are_rejected():
    env = splitcbf_env.gym_env("paper_s1")
    n = env.core.n_robots
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2 * n))
    env.reset(seed=0)
    with pytest.raises(
        EnvInputError, match=rf"^action must have shape \({2 * n},\), got \({n}, 2\)"
    ):
        env.step(np.zeros((n, 2)))
    with pytest.raises(EnvInputError, match=r"^action is not numeric"):
        env.step(["a"] * (2 * n))
    with pytest.raises(EnvInputError, match=r"^seed must be an int"):
        env.reset(seed=1.5)
    bad = np.zeros(2 * n)
    bad[3] = np.nan
    with pytest.raises(ValueError, match=r"robot_1 .*NaN"):
        env.step(bad)
    _, _, _, _, info = env.step(np.full(2 * n, 1.5))  # finite: clipped and flagged
    assert info["action_clipped"].all()


def test_stepping_after_the_end_raises():
    env = splitcbf_env.gym_env("paper_s1", max_cycles=2)
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape))
    assert env.step(np.zeros(env.action_space.shape))[3]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(env.action_space.shape))


def test_sb3_ppo_learns_on_it():
    sb3 = pytest.importorskip("stable_baselines3")
    env = splitcbf_env.gym_env("failure", randomize=10.0)
    model = sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    assert model.num_timesteps == 128
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert env.action_space.contains(action)


def test_rgb_array_frames_and_writable_observations():
    env = splitcbf_env.gym_env("failure", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    obs[:] = 0.0  # fresh arrays: writing into them never reaches the env
    first = env.render()
    obs, *_ = env.step(np.zeros(env.action_space.shape))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape == first.shape
    copy = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(copy.render(), frame)
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        splitcbf_env.gym_env("paper_s1", render_mode="human")


def test_gym_env_needs_no_torch_or_sb3():
    code = (
        "import sys, numpy as np, splitcbf_env\n"
        "e = splitcbf_env.gym_env('paper_s1'); e.reset(seed=0); e.step(np.zeros(10))\n"
        "bad = {'torch', 'stable_baselines3', 'ray', 'torchrl', 'pettingzoo'} & set(sys.modules)\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
