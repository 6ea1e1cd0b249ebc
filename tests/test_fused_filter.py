"""The compiled reference + filter of one copy (``fused.filter.filter_copy``), on the states of
rollouts of the compiled step: the reference velocity against eq. 13 written out here, the
filtered velocities, statuses, slacks and relaxed kinds and tasks against ``solve_exact`` on the
same state's full rows (``FusedStep.filter(..., full=True)``, whose rows tests/test_fused_rows.py
checks against finite differences), and every kept row holding where the status is ``ok``.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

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
from splitcbf_env.envs.actions import clip_actions
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.barriers import _ranks
from splitcbf_env.fused.filter import SOLVE, row_buffers
from splitcbf_env.fused.layout import allocate, to_state
from splitcbf_env.fused.step import FILTER, FusedStep
from splitcbf_env.safety.exact import solve_exact
from splitcbf_env.safety.problem import FilterStatus, RowKind


def _fused(env, state, action):
    """The reference and filter phases of the env's compiled step (``filter_copy`` for every
    copy, nothing moves): the step's own cached kernel, so this file compiles nothing."""
    step = FusedStep(
        env.world,
        velocity_mode=env.action_mode == "velocity",
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )
    new, out = allocate(step.consts, state.x.shape[0])
    out.action[:] = action
    args = (step.consts, to_state(state), out, new, row_buffers(step.consts, 0))
    step._launch(args, state.x.shape[0], True, SOLVE, FILTER)
    return out


def _reference(world, state, action, mode, p1, p2):
    """Eq. 13 (docs/model.md §5): u_ref = v_max a - p2 sum_m alpha_m n_m / (2 p1 v) over the
    pending tasks, n_m the unit vector from the task centre to the filtered point; in velocity
    mode u_ref = v_max a."""
    u_ref = world.v_max[None, :, None] * action
    if mode == "velocity":
        return u_ref
    heading = state.heading
    p = state.x + world.lookahead[None, :, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    diff = p[:, None] - world.task_center[None, :, None]
    dist = np.linalg.norm(diff, axis=-1, keepdims=True)
    unit = diff / np.where(dist > 0.0, dist, 1.0)
    pending = ~(state.satisfied | state.missed)
    pull = np.sum(np.where(pending[..., None, None], state.alpha[..., None], 0.0) * unit, axis=1)
    return u_ref - p2 * pull / world.speed[None, :, None] / (2.0 * p1)


def _compare(env, state, action, *, atol=1e-12):
    """Assert the fused stage equals eq. 13 and the exact solve of its rows; return the statuses."""
    ctrl = env.world.scenario.controller
    out = _fused(env, state, action)
    want = _reference(env.world, state, action, env.action_mode, ctrl.p1, ctrl.p2)
    np.testing.assert_allclose(out.u_ref, want, rtol=1e-12, atol=1e-12, err_msg="u_ref")
    full = FusedStep(
        env.world,
        backend="exact",
        velocity_mode=env.action_mode == "velocity",
        observation=ObservationConfig(),
        reward=RewardConfig(),
    ).filter(state, out.u_ref, full=True)
    res = solve_exact(full.problem)
    shape = state.failed.shape
    u = np.where(state.failed[..., None], 0.0, res.u.reshape(*shape, 2))
    got = (out.u_filter, out.status, out.slack, out.relaxed, out.deadline_relaxed)
    ref = (
        u,
        res.status.reshape(shape),
        res.max_slack().reshape(shape),
        res.relaxed_kinds().reshape(*shape, len(RowKind)),
        res.relaxed_tasks(env.world.n_tasks).reshape(*shape, env.world.n_tasks),
    )
    for name, a, b in zip(("u", "status", "slack", "relaxed", "tasks"), got, ref, strict=True):
        if a.dtype.kind == "f":
            np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    problem, ok = full.problem, res.status == FilterStatus.OK
    flat = out.u_filter.reshape(-1, 2)
    lhs = np.einsum("prk,pk->pr", problem.G, flat)
    tol = 1e-9 * (1.0 + np.abs(problem.b))
    assert np.all(((lhs <= problem.b + tol) | ~problem.valid)[ok])
    assert np.all(np.linalg.norm(flat[ok], axis=-1) <= problem.v_max[ok] * (1 + 1e-12))
    return ref[1]


def _sweep(scenario, steps=30, *, failure_rate=0.0, batch=4, randomize=15.0, atol=1e-12):
    """Roll out the compiled env in both action modes; check the stage at every state."""
    statuses = []
    for mode in ("coverage", "velocity"):
        env = BatchedEnv(
            scenario,
            batch,
            action_mode=mode,
            randomize=randomize,
            failure_rate=failure_rate,
        )
        tr = env.reset(seed=1)
        rng = np.random.default_rng(2)
        for _ in range(steps):
            action, _ = clip_actions(rng.uniform(-1.2, 1.2, (batch, env.n_robots, 2)))
            statuses.append(_compare(env, tr.state, action, atol=atol))
            tr = env.step(action)
    return np.concatenate([s.reshape(-1) for s in statuses])


@pytest.mark.parametrize(
    "name",
    [
        n for n in BUILTIN_SCENARIOS if n != "paper_s1_double"
    ],  # its rows are checked in test_double.py (the problem's u_ref is the velocity)
)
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
    _sweep(s, steps=20)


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
    assert len(scenario.robots) >= GRID_MIN_ROBOTS  # a team the old numpy path put on its grid
    status = _sweep(scenario, steps=12, batch=2, failure_rate=0.05, randomize=2.0)
    assert np.any(status == FilterStatus.RELAXED)


def test_nan_position_is_invalid_input_for_that_robot_only():
    env = BatchedEnv("multi_task", 2)
    tr = env.reset(seed=0)
    for _ in range(5):
        tr = env.step(np.zeros((2, env.n_robots, 2)))
    x = tr.state.x.copy()
    x[1, 2] = np.nan
    state = replace(tr.state, x=x)
    action = np.random.default_rng(0).uniform(-1.0, 1.0, (2, env.n_robots, 2))
    status = _compare(env, state, action)
    assert status[1, 2] == FilterStatus.INVALID_INPUT
    assert np.all(np.delete(status.reshape(-1), env.n_robots + 2) != FilterStatus.INVALID_INPUT)
    out = _fused(env, state, action)
    assert np.all(np.isnan(out.u_filter[1, 2])) and np.all(np.isfinite(out.u_filter[0]))


def test_deadline_ranks_are_numpys_stable_double_argsort():
    """Ties keep the task order and NaN goes last (the rank by share, docs/model.md §6)."""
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
    env = BatchedEnv(name, 8)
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
            kinds |= _fused(env, state, action).relaxed.any(axis=(0, 1))
    assert kinds[RowKind.ROBOT] and kinds[RowKind.DEADLINE]
    assert kinds[RowKind.OBSTACLE] or not len(env.world.obstacle_radius)
