"""The compiled reference + filter of one copy equals the numpy reference + exact filter.

``fused.filter.filter_copy`` is compared, on the states of numpy rollouts, with
``envs/actions.py: reference`` and ``engine.filter_velocities`` (``assemble`` + ``solve_exact``):
reference and filtered velocities, statuses, slacks and the relaxed kinds and tasks.
"""

import math
from dataclasses import replace

import numpy as np
import pytest
from numba import njit

from splitcbf_env import families
from splitcbf_env.config import (
    BUILTIN_SCENARIOS,
    Communication,
    ControllerConfig,
    Obstacle,
    Robot,
    Scenario,
    Sensing,
    Task,
    load_scenario,
)
from splitcbf_env.core.neighbours import GRID_MIN_ROBOTS
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.engine import filter_velocities
from splitcbf_env.envs.actions import clip_actions, reference
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.filter import SOLVE, _ranks, filter_copy, row_buffers
from splitcbf_env.fused.layout import allocate, pack, to_state
from splitcbf_env.safety.assemble import assemble
from splitcbf_env.safety.exact import solve_exact
from splitcbf_env.safety.problem import FilterStatus, RowKind


@njit  # not cached: a cached caller would keep a stale filter_copy
def _drive(c, s, out, rows):
    for e in range(s.x.shape[0]):
        filter_copy(c, s, e, out, rows, True, SOLVE)


def _fused(env, state, action):
    c = pack(
        env.world,
        velocity_mode=env.action_mode == "velocity",
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )
    _, out = allocate(c, state.x.shape[0])
    out.action[:] = action
    _drive(c, to_state(state), out, row_buffers(c, 0))
    return out


def _numpy(world, state, action, mode, *, raising=True):
    """The numpy stage: reference, filtered velocities and the result's per-robot fields."""
    u_ref = reference(world, state, action, mode)
    if raising:
        u, res = filter_velocities(world, state, u_ref, "exact")
    else:  # filter_velocities raises on non-finite input: solve as it does
        res = solve_exact(assemble(world, state, np.where(state.failed[..., None], 0.0, u_ref)))
        u = np.where(state.failed[..., None], 0.0, res.u.reshape(u_ref.shape))
    shape = state.failed.shape
    return (
        u_ref,
        u,
        res.status.reshape(shape),
        res.max_slack().reshape(shape),
        res.relaxed_kinds().reshape(*shape, len(RowKind)),
        res.relaxed_tasks(world.n_tasks).reshape(*shape, world.n_tasks),
    )


def _compare(env, state, action, *, raising=True, atol=1e-12):
    """Assert the fused stage equals the numpy one; return the numpy statuses."""
    ref = _numpy(env.world, state, action, env.action_mode, raising=raising)
    out = _fused(env, state, action)
    got = (out.u_ref, out.u_filter, out.status, out.slack, out.relaxed, out.deadline_relaxed)
    for name, a, b in zip(
        ("u_ref", "u", "status", "slack", "relaxed", "tasks"), got, ref, strict=True
    ):
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    return ref[2]


def _sweep(scenario, steps=30, *, failure_rate=0.0, batch=4, randomize=15.0, atol=1e-12):
    """Roll out the numpy env in both action modes; compare the stage at every state."""
    statuses = []
    for mode in ("coverage", "velocity"):
        env = BatchedEnv(
            scenario,
            batch,
            action_mode=mode,
            randomize=randomize,
            failure_rate=failure_rate,
            engine="reference",
        )
        tr = env.reset(seed=1)
        rng = np.random.default_rng(2)
        for _ in range(steps):
            action, _ = clip_actions(rng.uniform(-1.2, 1.2, (batch, env.n_robots, 2)))
            statuses.append(_compare(env, tr.state, action, atol=atol))
            tr = env.step(action)
    return np.concatenate([s.reshape(-1) for s in statuses])


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_built_ins(name):
    _sweep(name, failure_rate=0.05 if name == "paper_s2" else 0.0)


def test_seeded_families_relax_and_agree():
    statuses = []
    for seed in (0, 1):
        for scenario in (
            families.blocked(seed),
            families.unblocked(seed),
            families.failure(seed),
            families.crossing_paths(seed, moving=True),
            families.as_unicycles(families.crossing_paths(seed), seed),
            families.as_unicycles(families.blocked(seed), seed),
        ):
            statuses.append(_sweep(scenario, steps=25))
    status = np.concatenate(statuses)
    assert np.any(status == FilterStatus.RELAXED)  # the relaxation path is exercised
    assert np.any(status == FilterStatus.OK)


def test_limited_communication_and_random_failures():
    comm = Communication(range=150.0, dropout=0.3)
    _sweep(replace(load_scenario("failure"), communication=comm), failure_rate=0.1)
    _sweep(replace(load_scenario("multi_task"), communication=comm), failure_rate=0.2)


@pytest.mark.parametrize("class_k", ["quadratic", "cubic"])
def test_other_class_k(class_k):
    s = load_scenario("paper_s2")
    s = replace(s, controller=replace(s.controller, class_k=class_k))
    # numpy's array power differs from libm's pow in the last bit: cubic agrees to rounding
    _sweep(s, steps=20, atol=1e-12 if class_k == "quadratic" else 1e-9)


def _team(n):
    """N robots on a jittered ring around a task, two obstacles (one moving), connectivity."""
    rng = np.random.default_rng(5)
    ring = n * 16.0 / (2.0 * math.pi)
    robots = []
    for k in range(n):
        a, r = 2.0 * math.pi * k / n, ring * rng.uniform(0.97, 1.03)
        robots.append(Robot((r * math.cos(a), r * math.sin(a)), 5.0, 10.0))
    return Scenario(
        name=f"team_{n}",
        robots=tuple(robots),
        tasks=(Task((0.0, 0.0), 20.0, ring / 10.0 + 5.0), Task((ring, 0.0), 15.0, 8.0)),
        obstacles=(
            Obstacle((0.5 * ring, 0.0), 12.0),
            Obstacle((0.0, 0.5 * ring), 10.0, velocity=(1.0, -2.0)),
        ),
        sensing=Sensing(range=60.0),
        controller=ControllerConfig(),
    )


def test_large_team_against_the_grid_path():
    scenario = _team(70)
    assert len(scenario.robots) >= GRID_MIN_ROBOTS  # numpy takes the grid path
    status = _sweep(scenario, steps=12, batch=2, failure_rate=0.05, randomize=2.0)
    assert np.any(status == FilterStatus.RELAXED)


def test_nan_position_is_invalid_input_for_that_robot_only():
    env = BatchedEnv("multi_task", 2, engine="reference")
    tr = env.reset(seed=0)
    for _ in range(5):
        tr = env.step(np.zeros((2, env.n_robots, 2)))
    x = tr.state.x.copy()
    x[1, 2] = np.nan
    state = replace(tr.state, x=x)
    action = np.random.default_rng(0).uniform(-1.0, 1.0, (2, env.n_robots, 2))
    status = _compare(env, state, action, raising=False)
    assert status[1, 2] == FilterStatus.INVALID_INPUT
    assert np.all(np.delete(status.reshape(-1), env.n_robots + 2) != FilterStatus.INVALID_INPUT)
    out = _fused(env, state, action)
    assert np.all(np.isnan(out.u_filter[1, 2])) and np.all(np.isfinite(out.u_filter[0]))


def test_deadline_ranks_are_numpys_stable_double_argsort():
    """Ties keep the task order and NaN goes last, as assemble's rank by share."""
    rng = np.random.default_rng(3)
    for m in (0, 1, 2, 5, 9):
        for _ in range(20):
            key = rng.choice([-0.5, -0.25, 0.0, np.nan], m) + rng.choice([0.0, 1e-9], m)
            order, rank = np.empty(m, np.int64), np.empty(m, np.int64)
            _ranks(key, order, rank)
            expect = np.argsort(np.argsort(key, kind="stable"), kind="stable")
            np.testing.assert_array_equal(rank, expect)


@pytest.mark.parametrize("name", ["paper_s1", "crossing", "paper_s1_unicycle", "multi_task"])
def test_crowded_states_relax_every_level(name):
    """Overlapping robots (two at one spot, one at a task centre), some far outside: the
    obstacle, robot and connectivity rows relax too, and zero-normal rows count as slack."""
    env = BatchedEnv(name, 8, engine="reference")
    tr = env.reset(seed=0)
    rng = np.random.default_rng(4)
    b, n = 8, env.n_robots
    centre = env.world.task_center[0]
    spread = np.where(np.arange(b) < 6, 25.0, 900.0)[:, None, None]  # the last two: scattered
    x = centre + spread * rng.uniform(-1.0, 1.0, (b, n, 2))
    if len(env.world.obstacle_radius):
        x[:3, 0] = env.world.obstacle_center[0]  # inside an obstacle
    x[:, 1] = x[:, 2]
    x[::2, n - 1] = centre
    heading = rng.uniform(-np.pi, np.pi, (b, n))
    state = replace(tr.state, x=x, heading=heading)
    kinds = np.zeros(len(RowKind), bool)
    for mode in ("coverage", "velocity"):
        env.action_mode = mode
        for _ in range(3):
            action = rng.uniform(-1.0, 1.0, (b, n, 2))
            _compare(env, state, action)
            kinds |= _numpy(env.world, state, action, mode)[4].any(axis=(0, 1))
    assert kinds[RowKind.ROBOT] and kinds[RowKind.DEADLINE]
    assert kinds[RowKind.OBSTACLE] or not len(env.world.obstacle_radius)
