"""The batched environment: shapes, seeding, per-copy resets, numeric infos, bad input."""

import dataclasses

import numpy as np
import pytest

import splitcbf_env
from splitcbf_env import BatchedEnv, FilterStatus, RowKind
from splitcbf_env.agents import RandomPolicy, rollout
from splitcbf_env.envs.infos import INFO_KEYS
from splitcbf_env.envs.inputs import EnvInputError


def test_transition_shapes_and_types():
    env = BatchedEnv("multi_task", 3, randomize=10.0)
    tr = env.reset(seed=0)
    b, n, m = 3, env.n_robots, env.world.n_tasks
    assert tr.obs.shape == (b, n, env.obs_dim) and tr.obs.dtype == np.float32
    assert tr.reward.shape == (b, n) and tr.terminated.shape == tr.truncated.shape == (b,)
    assert tr.step is None
    tr = env.step(np.zeros((b, n, 2)))
    assert tr.step is not None and tr.step.u.shape == tr.info["u_safe"].shape == (b, n, 2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        tr.reward = None
    assert tr.info["relaxed"].shape == (b, n, len(RowKind))
    assert tr.info["alpha"].shape == (b, n, m)


def test_infos_are_numeric_with_the_same_keys_from_reset_on():
    env = BatchedEnv("paper_s2", 2, action_mode="velocity")
    steps = rollout(env, RandomPolicy(0), seed=0)
    shapes = {k: v.shape for k, v in steps[0].info.items()}
    assert tuple(steps[0].info) == INFO_KEYS
    for tr in steps:
        assert {k: v.shape for k, v in tr.info.items()} == shapes
        for key, value in tr.info.items():
            assert value.dtype.kind in "biuf", key
    relaxed = np.concatenate([tr.info["relaxed"].reshape(-1, len(RowKind)) for tr in steps])
    status = np.concatenate([tr.info["filter_status"].reshape(-1) for tr in steps])
    assert relaxed[:, RowKind.DEADLINE].any()  # paper_s2's blocked robot relaxes its deadline
    assert np.array_equal(relaxed.any(axis=1), status == FilterStatus.RELAXED)


def test_pettingzoo_infos_hold_only_numbers():
    env = splitcbf_env.parallel_env("paper_s2")
    _, infos = env.reset(seed=0)
    keys = set(infos["robot_0"])
    for _ in range(20):
        *_, infos = env.step({a: np.zeros(2) for a in env.agents})
        for info in infos.values():
            assert set(info) == keys
            for key, value in info.items():
                ok = isinstance(value, bool | int | float) or (
                    isinstance(value, np.ndarray) and value.dtype.kind in "biuf"
                )
                assert ok, (key, value)


def test_copy_e_with_seed_s_is_the_pettingzoo_env_with_seed_s_plus_e():
    env = BatchedEnv("paper_s2", 3, randomize=25.0)
    obs = env.reset(seed=4).obs
    for e in range(3):
        single = splitcbf_env.parallel_env("paper_s2", randomize=25.0)
        o, _ = single.reset(seed=4 + e)
        np.testing.assert_array_equal(obs[e], np.stack([o[a] for a in single.possible_agents]))


def test_masked_reset_touches_only_the_masked_copies():
    env = BatchedEnv("paper_s1", 3, randomize=20.0, action_mode="velocity")
    env.reset(seed=1)
    for _ in range(10):
        tr = env.step(np.full((3, 5, 2), 0.3))
    before = tr
    after = env.reset(mask=np.array([False, True, False]))
    for e in (0, 2):
        np.testing.assert_array_equal(after.obs[e], before.obs[e])
        np.testing.assert_array_equal(after.state.x[e], before.state.x[e])
        assert after.state.k[e] == 10
        for key in INFO_KEYS:
            np.testing.assert_array_equal(after.info[key][e], before.info[key][e])
    assert after.state.k[1] == 0 and not np.array_equal(after.state.x[1], before.state.x[1])
    assert np.all(after.info["u_safe"][1] == 0.0)


def test_truncation_per_copy():
    env = BatchedEnv("paper_s1", 2, max_cycles=3)
    env.reset(seed=0)
    for k in range(3):
        tr = env.step(np.zeros((2, 5, 2)))
        assert tr.truncated.tolist() == [k == 2] * 2
    env.reset(mask=np.array([True, False]))
    tr = env.step(np.zeros((2, 5, 2)))
    assert tr.truncated.tolist() == [False, True]


@pytest.mark.parametrize(
    ("actions", "message"),
    [
        (np.zeros((2, 5, 3)), r"shape \(2, 5, 2\)"),
        (np.zeros((5, 2)), r"shape \(2, 5, 2\)"),
        ("fast", "numeric"),
        (np.full((2, 5, 2), "1"), "numeric"),
        (np.zeros((2, 5, 2), complex), "numeric"),
        (np.where(np.arange(20).reshape(2, 5, 2) == 13, np.nan, 0.0), "robot_1 in copy 1"),
    ],
)
def test_bad_actions_are_named(actions, message):
    env = BatchedEnv("paper_s1", 2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, 5, 2)))
    env.reset(seed=0)
    before = env.state
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    assert env.state is before  # nothing happened


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"num_envs": True}, "num_envs"),
        ({"action_mode": "torque"}, "action_mode"),
        ({"backend": "gpu"}, "backend"),
        ({"max_cycles": -1}, "max_cycles"),
        ({"randomize": -2.0}, "randomize"),
    ],
)
def test_bad_options_are_named(kwargs, message):
    with pytest.raises((TypeError, ValueError), match=message):
        BatchedEnv("paper_s1", **{"num_envs": 1, **kwargs})


def test_masks_of_the_wrong_shape_are_errors():
    env = BatchedEnv("paper_s1", 2)
    with pytest.raises(ValueError, match="mask"):
        env.reset(mask=np.ones(3, bool))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seed": 1.9}, "seed"),  # the other bad seeds: tests/test_env.py
        ({"mask": np.array([0, 3])}, "mask must be a bool array"),
        ({"mask": np.array([np.nan, 1.0])}, "mask must be a bool array"),
    ],
)
def test_bad_reset_arguments_are_named(kwargs, message):
    env = BatchedEnv("paper_s1", 2, randomize=10.0)
    with pytest.raises(EnvInputError, match=message):
        env.reset(**kwargs)
    assert isinstance(EnvInputError(), ValueError) and isinstance(EnvInputError(), TypeError)
    np.testing.assert_array_equal(env.reset(seed=np.int64(3)).obs, env.reset(seed=3).obs)


def test_transitions_are_read_only():
    env = BatchedEnv("paper_s1", 2)
    env.reset(seed=0)
    tr = env.step(np.zeros((2, 5, 2)))
    x = env.state.x.copy()
    for array in (
        tr.obs,
        tr.reward,
        tr.terminated,
        tr.state.x,
        tr.state.alpha,
        tr.info["u_safe"],
        env.state.x,
    ):
        with pytest.raises(ValueError, match="read-only"):
            array[...] = 7
    tr.info["u_safe"] = None  # the dict is the caller's own
    np.testing.assert_array_equal(env.state.x, x)
    assert env.reset(mask=np.array([True, False])).info["u_safe"] is not None
    env.step(np.zeros((2, 5, 2)))  # the env's own arrays stay writable for it
