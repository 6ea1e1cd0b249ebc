"""Batched policies, their registry and the PettingZoo dict adapter."""

import sys

import numpy as np
import pytest

import splitcbf_env
from splitcbf_env import BatchedEnv
from splitcbf_env.agents import (
    POLICIES,
    DictPolicy,
    NearestTaskPolicy,
    PolicyError,
    make_policy,
    policy_action_mode,
    rollout,
)


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_batched_policies_act_per_copy(name):
    """A batch of three copies gets the same actions as each copy alone (deterministic ones)."""
    mode = policy_action_mode(name)
    env = BatchedEnv("multi_task", 3, action_mode=mode, randomize=20.0)
    policy = make_policy(name, env)
    tr = env.reset(seed=5)
    actions = policy(tr.obs, tr.info)
    assert actions.shape == (3, env.n_robots, 2) and np.all(np.abs(actions) <= 1.0 + 1e-12)
    if name == "random":
        return
    for e in range(3):
        one = BatchedEnv("multi_task", 1, action_mode=mode, randomize=20.0)
        t1 = one.reset(seed=5 + e)
        np.testing.assert_array_equal(make_policy(name, one)(t1.obs, t1.info)[0], actions[e])


def test_nearest_task_heads_for_the_task_by_field_name():
    env = BatchedEnv("paper_s1", action_mode="velocity")
    tr = env.reset(seed=0)
    act = NearestTaskPolicy(env)(tr.obs, tr.info)[0]
    to_task = env.world.task_center[0] - env.world.x0
    expected = to_task / np.linalg.norm(to_task, axis=-1, keepdims=True)
    np.testing.assert_allclose(act, expected, atol=1e-5)  # observations are float32


def test_dict_policy_equals_the_batched_rollout():
    pz = splitcbf_env.parallel_env("paper_s2")
    policy = DictPolicy(make_policy("cbf", pz), pz)
    obs, infos = pz.reset(seed=0)
    u = []
    while pz.agents:
        obs, _, _, _, infos = pz.step(policy(obs, infos))
        u.append([infos[a]["u_safe"] for a in pz.possible_agents])
    steps = rollout(BatchedEnv("paper_s2"), make_policy("cbf", BatchedEnv("paper_s2")), seed=0)
    np.testing.assert_array_equal(np.array(u), np.stack([tr.info["u_safe"][0] for tr in steps[1:]]))


def test_user_policy_class_by_module_path(tmp_path, monkeypatch):
    (tmp_path / "my_policies.py").write_text(
        "import numpy as np\n"
        "class Still:\n"
        "    def __init__(self, env):\n"
        "        self.n = env.n_robots\n"
        "    def reset(self, seed=None):\n"
        "        pass\n"
        "    def __call__(self, obs, info):\n"
        "        return np.zeros((*obs.shape[:2], 2))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    env = BatchedEnv("paper_s1", action_mode="velocity")
    policy = make_policy("my_policies:Still", env)
    steps = rollout(env, policy, seed=0)
    assert np.all(steps[-1].state.satisfied)  # the filter's deadline rows drive it in anyway
    assert np.all(steps[1].info["u_nominal"] == 0.0)


MARKING_POLICY = (
    "import os, numpy as np\n"
    "os.mkdir(os.environ['SPLITCBF_TEST_MARKER'])\n"
    "class P:\n"
    "    def __init__(self, env):\n"
    "        pass\n"
    "    def reset(self, seed=None):\n"
    "        pass\n"
    "    def __call__(self, obs, info):\n"
    "        return np.zeros((*obs.shape[:2], 2))\n"
)


def test_module_class_never_imports_from_the_current_folder(tmp_path, monkeypatch):
    (tmp_path / "evilmod.py").write_text(MARKING_POLICY)
    marker = tmp_path / "imported"
    monkeypatch.setenv("SPLITCBF_TEST_MARKER", str(marker))
    monkeypatch.delenv("PYTHONPATH", raising=False)
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))  # what `python -m` does: the cwd first
    monkeypatch.syspath_prepend("")  # and `python -c`
    env = BatchedEnv("paper_s1", action_mode="velocity")
    with pytest.raises(PolicyError, match=r"cannot import module 'evilmod'.*not searched"):
        make_policy("evilmod:P", env)
    assert not marker.exists()
    make_policy(f"{tmp_path / 'evilmod.py'}:P", env)  # a file named on the command line runs
    assert marker.exists()
    marker.rmdir()
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))  # a folder the user named: imported
    make_policy("evilmod:P", env)
    assert marker.exists()
    monkeypatch.delitem(sys.modules, "evilmod")


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nerest", "did you mean 'nearest'"),
        ("no_such_module:Cls", "cannot import module"),
        ("json:NoSuchClass", "has no 'NoSuchClass'"),
        ("os:system", "a builtin_function_or_method, not a policy class"),
        ("json:JSONDecoder", r"JSONDecoder is not a policy: it needs __call__\(self, obs, info\)"),
        ("collections:Counter", r"needs __call__"),
        ("splitcbf_env.agents.base:core_env", "a function, not a policy class"),
        ("no/such/file.py:Cls", "no Python file no/such/file.py"),
    ],
)
def test_bad_policy_specs_are_named(spec, message):
    with pytest.raises(PolicyError, match=message):
        make_policy(spec, BatchedEnv("paper_s1"))


def test_cbf_baseline_needs_coverage_mode():
    with pytest.raises(ValueError, match="coverage"):
        make_policy("cbf", BatchedEnv("paper_s1", action_mode="velocity"))


def test_a_built_in_that_cannot_run_the_env_is_a_policy_error():
    env = BatchedEnv("paper_s1", action_mode="velocity")
    with pytest.raises(PolicyError, match=r"--policy cbf: .*action_mode='coverage'"):
        make_policy("cbf", env)


def test_greedy_assignment_gives_each_target_to_its_closest_free_robot():
    from splitcbf_env.agents.oracle import greedy_assignment

    inf = np.inf
    dist = np.array(
        [
            [[1.0, 2.0], [0.5, 4.0], [3.0, 3.5]],  # robot 1 is closer to target 0 than robot 0
            [[1.0, inf], [2.0, inf], [inf, inf]],  # one target left: one robot gets it
        ]
    )
    np.testing.assert_array_equal(greedy_assignment(dist), [[1, 0, -1], [0, -1, -1]])


def test_oracle_heads_for_distinct_undetected_targets_and_else_for_the_deadline():
    from splitcbf_env.core.nominal import deadline_pull

    env = BatchedEnv("search", 2, action_mode="velocity", randomize=30.0)
    tr = env.reset(seed=2)
    oracle = make_policy("oracle", env)
    actions = oracle(tr.obs, tr.info)
    np.testing.assert_allclose(np.linalg.norm(actions, axis=-1), 1.0)  # full speed
    to = env.world.targets[None, None] - env.state.x[:, :, None]
    unit = to / np.linalg.norm(to, axis=-1, keepdims=True)
    chosen = np.argmax(np.einsum("bnk,bntk->bnt", actions, unit), axis=-1)
    np.testing.assert_allclose(
        np.take_along_axis(unit, chosen[..., None, None], 2)[:, :, 0], actions
    )
    for b in range(2):
        assert len(set(chosen[b])) == env.n_robots and not env.state.detected[b, chosen[b]].any()
        d = np.linalg.norm(to[b], axis=-1)
        i, j = np.unravel_index(np.argmin(np.where(env.state.detected[b], np.inf, d)), d.shape)
        assert chosen[b, i] == j  # the closest pair of all is matched
    none = BatchedEnv("paper_s1", action_mode="velocity")  # no targets: the deadline term
    t1 = none.reset(seed=0)
    pull = deadline_pull(none.world, none.state) / none.world.v_max[None, :, None]
    np.testing.assert_array_equal(
        make_policy("oracle", none)(t1.obs, t1.info), np.clip(pull, -1, 1)
    )
