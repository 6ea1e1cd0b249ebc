"""Rows as data: the compiled row kernel's buffers and ``FusedStep.filter``'s results.

The full result's rows (``FusedStep.filter(..., full=True).problem``) equal
``safety/assemble.py``'s valid rows in order (kind, index, level exactly; weight, G, b to 1e-12),
on states of numpy rollouts; the summary result, the ``off`` and ``qpsolvers`` backends and
non-finite input give the statuses the numpy filter gives.
"""

from dataclasses import replace

import numpy as np
import pytest

from splitcbf_env import families
from splitcbf_env.config import Communication, load_scenario
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.engine import filter_velocities
from splitcbf_env.envs.actions import clip_actions, reference
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.step import FusedStep
from splitcbf_env.safety.assemble import assemble
from splitcbf_env.safety.exact import solve_exact
from splitcbf_env.safety.problem import FilterStatus, RowKind

SCENARIOS = {
    "paper_s2": lambda: load_scenario("paper_s2"),
    "paper_s1_unicycle": lambda: load_scenario("paper_s1_unicycle"),
    "multi_task_comm": lambda: replace(
        load_scenario("multi_task"), communication=Communication(range=150.0, dropout=0.2)
    ),
    "failure": lambda: load_scenario("failure"),
}


def _fused(env, backend="exact"):
    return FusedStep(
        env.world,
        backend=backend,
        velocity_mode=env.action_mode == "velocity",
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )


def _states(scenario, steps=40, batch=3, failure_rate=0.0):
    """States of a numpy rollout with the references at each (the env's own, from actions)."""
    env = BatchedEnv(scenario, batch, randomize=15.0, failure_rate=failure_rate, engine="reference")
    tr = env.reset(seed=3)
    rng = np.random.default_rng(4)
    for _ in range(steps):
        action, _ = clip_actions(rng.uniform(-1.2, 1.2, (batch, env.n_robots, 2)))
        yield env, tr.state, reference(env.world, tr.state, action, env.action_mode)
        tr = env.step(action)


def _valid_rows(problem, p):
    rows = np.flatnonzero(problem.valid[p])
    return {
        "kind": problem.kind[p, rows],
        "index": problem.index[p, rows],
        "level": problem.level[p, rows],
        "weight": problem.weight[p, rows],
        "G": problem.G[p, rows],
        "b": problem.b[p, rows],
    }


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_full_rows_equal_the_assembled_rows(name):
    kinds = set()
    step = None
    for env, state, u_ref in _states(SCENARIOS[name](), failure_rate=0.1):
        step = step or _fused(env)
        full = step.filter(state, u_ref, full=True)
        stopped = np.where(state.failed[..., None], 0.0, u_ref)
        numpy = assemble(env.world, state, stopped)
        np.testing.assert_array_equal(full.problem.u_ref, numpy.u_ref)
        np.testing.assert_array_equal(full.problem.v_max, numpy.v_max)
        for p in range(numpy.size):
            got, want = _valid_rows(full.problem, p), _valid_rows(numpy, p)
            for key in ("kind", "index", "level"):
                np.testing.assert_array_equal(got[key], want[key], err_msg=f"{key} of robot {p}")
            for key in ("weight", "G", "b"):
                np.testing.assert_allclose(got[key], want[key], rtol=0, atol=1e-12, err_msg=key)
            kinds.update(int(k) for k in got["kind"])
        res = solve_exact(numpy)
        np.testing.assert_allclose(full.u, res.u, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(full.status, res.status)
        np.testing.assert_allclose(full.max_slack(), res.max_slack(), rtol=0, atol=1e-12)
        assert [full.relaxed_rows(p) for p in range(numpy.size)] == [
            res.relaxed_rows(p) for p in range(numpy.size)
        ]
        # the summary result answers the same per-robot questions without the rows
        summary = step.filter(state, u_ref)
        assert summary.problem.b.shape == (numpy.size, 0)
        np.testing.assert_array_equal(summary.u, full.u)
        np.testing.assert_array_equal(summary.status, full.status)
        np.testing.assert_array_equal(summary.max_slack(), full.max_slack())
        np.testing.assert_array_equal(summary.relaxed_kinds(), full.relaxed_kinds())
        m = env.world.n_tasks
        np.testing.assert_array_equal(summary.relaxed_tasks(m), full.relaxed_tasks(m))
    expected = {RowKind.ROBOT, RowKind.CONNECTIVITY, RowKind.DEADLINE}
    if name == "paper_s1_unicycle":
        expected.add(RowKind.INPUT)
    assert expected <= kinds


def _blocked_states():
    """States of ``blocked(0)`` standing still in velocity mode, from before to after the
    blocked robot starts relaxing its deadline row (about step 181)."""
    env = BatchedEnv(families.blocked(0), 2, action_mode="velocity", engine="reference")
    state = env.reset(seed=3).state
    u_ref = np.zeros((2, env.n_robots, 2))
    for k in range(190):
        if k >= 176 and k % 3 == 0:
            yield env, state, u_ref
        state = env.step(u_ref).state


def test_filter_statuses_per_backend():
    states = list(_blocked_states())
    env = states[0][0]
    exact, off, qp = (_fused(env, b) for b in ("exact", "off", "qpsolvers"))
    seen = set()
    for _, state, u_ref in states:
        _, want = filter_velocities(env.world, state, u_ref, "exact")
        got = exact.filter(state, u_ref, full=True)
        np.testing.assert_array_equal(got.status, want.status)
        seen.update(int(s) for s in got.status)
        res = qp.filter(state, u_ref)
        _, want_qp = filter_velocities(env.world, state, u_ref, "qpsolvers")
        assert set(res.status.tolist()) <= {FilterStatus.OK, FilterStatus.RELAXED}
        np.testing.assert_array_equal(res.status, want_qp.status)
        np.testing.assert_allclose(res.u, want_qp.u, rtol=0, atol=1e-6)
        assert res.problem.b.shape[1] > 0  # qpsolvers always returns its rows
        _, want_off = filter_velocities(env.world, state, u_ref, "off")
        got_off = off.filter(state, u_ref)
        assert np.all(got_off.status == FilterStatus.OFF) and got_off.slack.shape[1] == 0
        np.testing.assert_array_equal(got_off.u, want_off.u)
        assert not np.any(got_off.relaxed_kinds())
    assert {FilterStatus.OK, FilterStatus.RELAXED} <= seen
    with pytest.raises(ValueError, match="kept no rows"):
        exact.filter(state, u_ref).relaxed_rows(0)


def test_non_finite_reference_is_invalid_input_not_an_exception():
    env = BatchedEnv("paper_s1", 1, engine="reference")
    state = env.reset(seed=0).state
    u_ref = np.zeros((1, env.n_robots, 2))
    u_ref[0, 2, 1] = np.inf
    for backend in ("exact", "off"):
        res = _fused(env, backend).filter(state, u_ref)
        assert res.status[2] == FilterStatus.INVALID_INPUT and np.all(np.isnan(res.u[2]))
        assert np.all(np.delete(res.status, 2) != FilterStatus.INVALID_INPUT)
