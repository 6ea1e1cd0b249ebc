"""The PettingZoo env: conformance checkers, determinism, pickling, the filter's guarantees, bad input."""

import copy
import pickle
import types
import warnings

import cloudpickle
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)
from pettingzoo.utils import parallel_to_aec

import splitcbf_env
from splitcbf_env.agents import (
    AdversarialPolicy,
    CBFBaseline,
    DictPolicy,
    NearestTaskPolicy,
    RandomPolicy,
)
from splitcbf_env.config import BUILTIN_SCENARIOS, load_scenario
from splitcbf_env.envs.infos import INFO_KEYS
from splitcbf_env.simulate import simulate

SCENARIOS = ["paper_s1", "paper_s2", "multi_task", "search"]
ALL = list(BUILTIN_SCENARIOS)  # with failures, moving obstacles and unicycles
MODES = ["coverage", "velocity"]


@pytest.fixture(autouse=True)
def warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.mark.parametrize("scenario", ALL)
@pytest.mark.parametrize("mode", MODES)
def test_pettingzoo_checkers(scenario, mode):
    def make(**kw):
        return splitcbf_env.parallel_env(scenario, action_mode=mode, **kw)

    parallel_api_test(make(), num_cycles=200)
    api_test(parallel_to_aec(make()), num_cycles=200)  # the one that checks obs in space
    seed_test(lambda: parallel_to_aec(make()), num_cycles=50)
    seed_test(lambda: parallel_to_aec(make(randomize=20.0)), num_cycles=50)
    parallel_seed_test(make, num_cycles=50)
    max_cycles_test(
        types.SimpleNamespace(parallel_env=make, env=lambda **kw: parallel_to_aec(make(**kw)))
    )


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_render_checker(scenario):
    with warnings.catch_warnings():  # the checker's "human" mode: headless here, and says so
        warnings.filterwarnings("ignore", "render_mode='human' needs an interactive", UserWarning)
        render_test(
            lambda render_mode=None: parallel_to_aec(
                splitcbf_env.parallel_env(scenario, render_mode=render_mode)
            )
        )


def test_aec_factories():
    env = splitcbf_env.env("paper_s1")
    with pytest.raises(Exception, match="reset"):
        env.step(np.zeros(2, np.float32))
    api_test(splitcbf_env.env("paper_s2"), num_cycles=50)
    api_test(splitcbf_env.raw_env("multi_task"), num_cycles=50)


def episode(env, policy, seed):
    """One episode of a PettingZoo env through the dict adapter of a batched policy."""
    policy = DictPolicy(policy, env)
    policy.reset(seed)
    obs, infos = env.reset(seed=seed)
    out = [(obs, infos)]
    while env.agents:
        obs, rew, term, trunc, infos = env.step(policy(obs, infos))
        out.append((obs, rew, term, trunc, infos))
    return out


def infos_of(steps):
    """The infos of every step of :func:`episode` (the reset's first)."""
    return [step[-1] for step in steps]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_whole_episode_determinism(scenario):
    runs = [
        episode(
            splitcbf_env.parallel_env(scenario, action_mode="velocity", randomize=25.0),
            RandomPolicy(),
            seed=7,
        )
        for _ in range(2)
    ]
    assert len(runs[0]) == len(runs[1]) > 100
    assert data_equivalence(runs[0], runs[1], exact=True)
    other = episode(
        splitcbf_env.parallel_env(scenario, action_mode="velocity", randomize=25.0),
        RandomPolicy(),
        seed=8,
    )
    assert not data_equivalence(runs[0][0][0], other[0][0], exact=True)  # seeds matter


@pytest.mark.parametrize(
    "copier",
    [
        copy.deepcopy,
        lambda e: pickle.loads(pickle.dumps(e)),
        lambda e: cloudpickle.loads(cloudpickle.dumps(e)),
    ],
    ids=["deepcopy", "pickle", "cloudpickle"],
)
def test_copy_mid_episode_continues_identically(copier):
    env = splitcbf_env.parallel_env(
        "multi_task", action_mode="velocity", randomize=10.0, render_mode="rgb_array"
    )
    policy = DictPolicy(RandomPolicy(3), env)
    obs, infos = env.reset(seed=3)
    for _ in range(50):
        obs, _, _, _, infos = env.step(policy(obs, infos))
    env.render()
    twin = copier(env)
    for _ in range(200):
        actions = policy(obs, infos)
        a = env.step(actions)
        b = twin.step(actions)
        assert data_equivalence(a, b, exact=True)
        obs, infos = a[0], a[4]
    assert twin.render().shape == env.render().shape


@pytest.mark.parametrize("scenario", ALL)
def test_cbf_baseline_reproduces_simulate(scenario):
    env = splitcbf_env.parallel_env(scenario)
    history = infos_of(episode(env, CBFBaseline(env), seed=0))
    traj, summary = simulate(load_scenario(scenario))
    steps = len(history) - 1
    u_env = np.array(  # a failed robot (scenario "failure") leaves the dicts and stands still
        [
            [h[a]["u_safe"] if a in h else np.zeros(2) for a in env.possible_agents]
            for h in history[1:]
        ]
    )
    np.testing.assert_allclose(u_env, traj.u[:steps], rtol=0, atol=1e-12)
    np.testing.assert_allclose(env.world_state.x[0], traj.x[steps], rtol=0, atol=1e-12)
    final = history[-1][env.possible_agents[0]]
    assert list(final["tasks_satisfied"]) == [t["satisfied"] for t in summary["tasks"]]


@pytest.mark.parametrize("scenario", ["paper_s1", "paper_s2"])
@pytest.mark.parametrize(
    "make_policy", [lambda env: RandomPolicy(5), AdversarialPolicy], ids=["random", "adversarial"]
)
def test_filter_on_keeps_everyone_safe_and_on_time(scenario, make_policy):
    env = splitcbf_env.parallel_env(scenario, action_mode="velocity")
    history = infos_of(episode(env, make_policy(env), seed=0))
    assert not any(h[a]["collision"] for h in history[1:] for a in env.possible_agents)
    assert not np.any(history[-1]["robot_0"]["deadline_missed"])
    assert np.all(history[-1]["robot_0"]["tasks_satisfied"])


@pytest.mark.parametrize("scenario", ["paper_s1", "paper_s2"])
def test_filter_off_lets_the_same_policies_fail(scenario):
    env = splitcbf_env.parallel_env(scenario, action_mode="velocity", backend="off")
    adversarial = infos_of(episode(env, AdversarialPolicy(env), seed=0))
    assert any(h[a]["collision"] for h in adversarial[1:] for a in env.possible_agents)
    assert np.all(adversarial[-1]["robot_0"]["deadline_missed"])
    random = infos_of(episode(env, RandomPolicy(5), seed=0))
    assert np.all(random[-1]["robot_0"]["deadline_missed"])


def test_nearest_task_policy_meets_the_paper_deadline():
    env = splitcbf_env.parallel_env("paper_s1", action_mode="velocity")
    history = infos_of(episode(env, NearestTaskPolicy(env), seed=0))
    assert np.all(history[-1]["robot_0"]["tasks_satisfied"])
    assert len(history) < 200  # full speed: much earlier than the CBF baseline's 14.45 s


def test_infos_are_fresh_and_deadlines_monotone():
    env = splitcbf_env.parallel_env("paper_s1", action_mode="velocity", backend="off")
    obs, infos = env.reset(seed=0)
    keys = set(INFO_KEYS)
    previous_missed = np.zeros(1, bool)
    t = 0.0
    while env.agents:
        old = infos
        obs, _rew, _term, _trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
        t += 0.05
        for agent, info in infos.items():
            assert keys <= set(info)
            assert info is not old[agent] and info["alpha"] is not old[agent]["alpha"]
            assert env.observation_space(agent).contains(obs[agent])
        missed = infos["robot_0"]["deadline_missed"]
        assert np.all(missed >= previous_missed)
        if t <= 15.0 - 1e-9:
            assert not missed.any()
        previous_missed = missed
    assert previous_missed.all()  # standing still misses the deadline, after it passes


def test_bad_actions_are_named():
    env = splitcbf_env.parallel_env("paper_s1")
    with pytest.raises(RuntimeError, match="reset"):
        env.step({a: np.zeros(2) for a in env.possible_agents})
    env.reset(seed=0)
    good = {a: np.zeros(2, np.float32) for a in env.agents}
    cases = [
        ({**good, "robot_2": np.array([np.nan, 0.0])}, "robot_2.*NaN"),
        ({**good, "robot_1": np.array([np.inf, 0.0])}, "robot_1.*NaN or inf"),
        ({**good, "robot_0": np.zeros(3)}, r"robot_0.*shape \(2,\)"),
        ({**good, "robot_0": np.zeros((1, 2))}, r"robot_0.*shape"),
        ({**good, "robot_9": np.zeros(2)}, "unknown.*robot_9"),
        ({k: v for k, v in good.items() if k != "robot_3"}, "robot_3"),
        ({**good, "robot_4": "fast"}, "robot_4.*not numeric"),
        ({**good, "robot_4": ["1", "0"]}, "robot_4.*not numeric"),
        ({**good, "robot_4": np.array([1 + 1j, 0])}, "robot_4.*not numeric"),
    ]
    for actions, message in cases:
        with pytest.raises(ValueError, match=message):
            env.step(actions)
    _obs, _rew, *_, infos = env.step({**good, "robot_0": [5.0, 0.0], "robot_1": np.ones(2)})
    assert infos["robot_0"]["action_clipped"] and not infos["robot_1"]["action_clipped"]
    env.step({a: [0.5, -0.5] for a in env.agents})  # lists are accepted


def test_clipping_equals_the_clipped_action():
    a = splitcbf_env.parallel_env("paper_s1", action_mode="velocity")
    b = splitcbf_env.parallel_env("paper_s1", action_mode="velocity")
    a.reset(seed=0)
    b.reset(seed=0)
    ra = a.step({x: np.array([3.0, -0.2]) for x in a.agents})
    rb = b.step({x: np.array([1.0, -0.2]) for x in b.agents})
    np.testing.assert_array_equal(ra[0]["robot_0"], rb[0]["robot_0"])
    assert ra[4]["robot_0"]["action_clipped"] and not rb[4]["robot_0"]["action_clipped"]


def test_step_after_the_end_is_an_error():
    env = splitcbf_env.parallel_env("paper_s1", max_cycles=3)
    env.reset(seed=0)
    for _ in range(3):
        env.step({a: np.zeros(2) for a in env.agents})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"action_mode": "torque"}, "action_mode"),
        ({"backend": "gpu"}, "backend"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"max_cycles": 2.5}, "max_cycles"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"randomize": -1.0}, "randomize"),
        ({"randomize": float("nan")}, "randomize"),
        ({"randomize": 1e308}, "randomize"),
        ({"backend": 3}, "backend"),
    ],
)
def test_bad_options_are_named(kwargs, message):
    with pytest.raises((TypeError, ValueError), match=message):
        splitcbf_env.parallel_env("paper_s1", **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"seed": 1.9}, "seed"),
        ({"seed": "3"}, "seed"),
        ({"seed": True}, "seed"),
        ({"seed": -1}, "seed"),
        ({"options": "junk"}, "options"),
    ],
)
@pytest.mark.parametrize("factory", [splitcbf_env.parallel_env, splitcbf_env.env])
def test_bad_reset_arguments_are_named(factory, kwargs, message):
    env = factory("paper_s1")
    with pytest.raises(ValueError, match=message):
        env.reset(**kwargs)
    env.reset(seed=np.int64(3), options={"unused": 1})


def test_spaces_and_state():
    env = splitcbf_env.parallel_env("multi_task")
    env.reset(seed=0)
    spaces_ = [env.observation_space(a) for a in env.agents]
    assert all(s == spaces_[0] for s in spaces_)
    assert all(env.observation_space(a) is env.observation_space(a) for a in env.agents)
    assert all(env.action_space(a) == env.action_space("robot_0") for a in env.agents)
    assert env.state().shape == (len(env.agents) * env.observation_space("robot_0").shape[0],)
    assert env.state().dtype == np.float32
    box = env.state_space
    assert (box.shape, box.dtype, box.low.min(), box.high.max()) == (
        env.state().shape,
        np.float32,
        -1.0,
        1.0,
    )
    for space in (env.observation_space, env.action_space):
        with pytest.raises(ValueError, match="no_such_agent"):
            space("no_such_agent")


@pytest.mark.parametrize("scenario", ["paper_s2", "failure"])
def test_state_checker_parallel_and_aec(scenario):
    from pettingzoo.test import state_test

    aec = splitcbf_env.env(scenario)
    aec.reset(seed=0)
    assert aec.state_space == splitcbf_env.parallel_env(scenario).state_space
    assert aec.state_space.contains(aec.state())
    state_test(splitcbf_env.env(scenario), splitcbf_env.parallel_env(scenario), num_cycles=50)


def test_returned_arrays_are_fresh():
    env = splitcbf_env.parallel_env("paper_s1")
    obs, infos = env.reset(seed=0)
    state = env.state()
    obs["robot_0"][:] = 7
    infos["robot_0"]["u_safe"][:] = 7
    env.state()[:] = 7
    np.testing.assert_array_equal(env.state(), state)
    obs, *_, infos = env.step({a: np.zeros(2) for a in env.agents})
    state = env.state()
    obs["robot_1"][:] = 7
    assert not np.shares_memory(obs["robot_0"], obs["robot_2"])
    np.testing.assert_array_equal(env.state(), state)
    np.testing.assert_array_equal(env.world_state.x, env.core.state.x)


@pytest.mark.parametrize("close", [True, False])
def test_a_dropped_env_is_freed(close):
    import gc
    import weakref

    env = splitcbf_env.parallel_env("paper_s1", render_mode="rgb_array")
    env.reset(seed=0)
    env.observation_space("robot_0")
    env.render()
    ref, figure = weakref.ref(env), weakref.ref(env._renderer.fig)
    if close:
        env.close()
    del env
    gc.collect()
    assert ref() is None and figure() is None


def test_rgb_frames_reuse_one_figure():
    env = splitcbf_env.parallel_env("multi_task", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    renderer = env._renderer
    artists = len(renderer.ax.get_children())
    for k in range(1, 151):  # 7.5 s of the episode, drawn every 10th step
        env.step({a: np.zeros(2) for a in env.agents})
        if k % 10 == 0:
            frame = env.render()
    assert env._renderer is renderer and len(renderer.ax.get_children()) == artists
    assert frame.dtype == np.uint8 and frame.shape == first.shape and frame.shape[-1] == 3
    assert not np.array_equal(frame, first)
    env.close()


def test_randomize_moves_starts_reproducibly():
    env = splitcbf_env.parallel_env("paper_s2", randomize=30.0)
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=1)
    c, _ = env.reset(seed=2)
    assert data_equivalence(a, b, exact=True) and not data_equivalence(a, c, exact=True)
    x = env.world_state.x[0]
    assert np.all(np.linalg.norm(x - env.world.x0, axis=-1) <= 30.0 + 1e-9)
