"""Rows as data: the compiled row kernel's buffers and ``FusedStep.filter``'s results.

Each barrier kind's rows (``FusedStep.filter(..., full=True).problem``) are checked against the
barrier written out here from docs/model.md §2, §4, §9: which rows exist and in which order
(kind, index, relaxation level exactly), the weight, the normal G against central finite
differences of the barrier along u (h(p + eps u) - h(p - eps u) ~ 2 eps grad h . u, since a
row is -grad h . u <= kappa(h) + dh/dt) and b against kappa(h) plus the time derivative from
finite differences in t (moving obstacles, the deadline). States come from rollouts of the
compiled step. The exact solve inside the kernel equals ``solve_exact`` on the same rows and
agrees with the ``qpsolvers`` backend; the summary result, the ``off`` backend and non-finite
input give the documented statuses.
"""

from dataclasses import replace

import numpy as np
import pytest

from splitcbf_env import families
from splitcbf_env.config import Communication, load_scenario
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.envs.actions import clip_actions
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.models import MODELS
from splitcbf_env.fused.step import FusedStep
from splitcbf_env.safety.exact import solve_exact
from splitcbf_env.safety.problem import FilterStatus, RowKind
from splitcbf_env.safety.qp_backend import POLYGON_BOUND

SCENARIOS = {
    "paper_s2": lambda: load_scenario("paper_s2"),
    "paper_s1_unicycle": lambda: load_scenario("paper_s1_unicycle"),
    "multi_task_comm": lambda: replace(
        load_scenario("multi_task"), communication=Communication(range=150.0, dropout=0.2)
    ),
    "failure": lambda: load_scenario("failure"),
    "moving_obstacle": lambda: families.crossing_paths(1),
}
EPS = 1e-4


def _fused(env, backend="exact"):
    return FusedStep(
        env.world,
        backend=backend,
        velocity_mode=env.action_mode == "velocity",
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )


def _states(scenario, steps=40, batch=3, failure_rate=0.0, every=4):
    """States of a rollout of the compiled step under random actions, with random references."""
    env = BatchedEnv(scenario, batch, randomize=15.0, failure_rate=failure_rate)
    tr = env.reset(seed=3)
    rng = np.random.default_rng(4)
    for k in range(steps):
        action, _ = clip_actions(rng.uniform(-1.2, 1.2, (batch, env.n_robots, 2)))
        if k % every == 0:
            yield env, tr.state, rng.uniform(-20.0, 20.0, (batch, env.n_robots, 2))
        tr = env.step(action)


def _kappa(name, gain, r):
    """docs/model.md §3's extended class-K functions, written out."""
    return {"linear": gain * r, "quadratic": gain * r * abs(r), "cubic": gain * r**3}[name]


def _expected_rows(world, state, e, i):
    """Robot i's rows of copy e from docs/model.md §4, §9: (kind, index, level, weight, share,
    the barrier H(p, t) at the filtered point p, its time shift), in the documented order."""
    s = world.scenario
    x, t, alpha, failed = state.x[e], float(state.t[e]), state.alpha[e], state.failed[e]
    if failed[i]:
        return []
    theta = state.heading[e]
    lk = world.lookahead
    grow = lk + 0.5 * world.accel * s.dt**2  # l, plus a double integrator's pad (§9.8)
    p = x + lk[:, None] * np.stack([np.cos(theta), np.sin(theta)], -1)
    sense, rho = s.sensing.range, world.radius
    rows = []
    for k in range(len(world.obstacle_radius)):
        o, v, r = world.obstacle_center[k], world.obstacle_velocity[k], world.obstacle_radius[k]
        if np.linalg.norm(x[i] - (o + v * t)) - r <= sense:

            def h(q, tau, o=o, v=v, r=r):
                return np.sum((q - (o + v * tau)) ** 2) - (rho[i] + grow[i] + r) ** 2

            rows.append((RowKind.OBSTACLE, k, 0, 1.0, 1.0, h, 0.0))
    for j in range(len(rho)):
        if j != i and np.linalg.norm(x[i] - x[j]) - rho[j] <= sense:

            def h(q, tau, j=j):
                return np.sum((q - p[j]) ** 2) - (rho[i] + grow[i] + rho[j] + grow[j]) ** 2

            rows.append((RowKind.ROBOT, j, 0, 1.0, 1.0 if failed[j] else 0.5, h, 0.0))
    if s.connectivity is not None:
        centre, r0 = np.asarray(s.connectivity.center), s.connectivity.radius - grow[i]

        def h(q, tau):
            return r0**2 - np.sum((q - centre) ** 2)

        rows.append((RowKind.CONNECTIVITY, 0, 1, 1.0, 1.0, h, 0.0))
    if world.unicycle[i]:
        rows += [(RowKind.INPUT, r, -1, 1.0, 1.0, None, 0.0) for r in range(6)]
    key = -alpha[:, i] + 1e-9 * world.deadline / max(np.max(world.deadline, initial=0.0), 1e-300)
    rank = np.argsort(np.argsort(key, kind="stable"), kind="stable")
    for m in range(world.n_tasks):
        a = alpha[m, i]
        if state.satisfied[e, m] or state.missed[e, m] or not a > 0.0:
            continue

        def h(q, tau, m=m, a=a):
            reach = world.task_radius[m] - lk[i]
            dist = np.linalg.norm(q - world.task_center[m])
            return a * ((world.deadline[m] - tau) - (dist - reach) / world.speed[i])

        shift = a * (s.deadline_margin + s.dt)
        rows.append((RowKind.DEADLINE, m, 2 + int(rank[m]), 1.0 / a, 1.0, h, shift))
    return rows, p[i], t


def _check_robot(world, c, state, problem, e, i, rng):
    """Robot i's kept rows against :func:`_expected_rows` (finite differences for G and b; input
    rows against the robot's model entry, called as plain Python on the step's ``Consts`` c)."""
    n = state.x.shape[1]
    row = e * n + i
    valid = np.flatnonzero(problem.valid[row])
    expected = _expected_rows(world, state, e, i)
    if not expected:
        assert valid.size == 0
        return set()
    rows, p, t = expected
    got = [(int(problem.kind[row, r]), int(problem.index[row, r])) for r in valid]
    assert got == [(int(k), idx) for k, idx, *_ in rows], f"rows of robot {i}"
    np.testing.assert_array_equal(problem.level[row, valid], [lv for _, _, lv, *_ in rows])
    np.testing.assert_allclose(
        problem.weight[row, valid], [w for _, _, _, w, *_ in rows], rtol=1e-15
    )
    ctrl, model = world.scenario.controller, MODELS[c.model[i]]
    for r, (kind, idx, _, _, share, h, shift) in zip(valid, rows, strict=True):
        G, b = problem.G[row, r], problem.b[row, r]
        if kind == RowKind.INPUT:
            gx, gy, bound = model.input_row(c, state.heading[e], state.v[e], i, idx)
            np.testing.assert_allclose(G, [gx, gy], rtol=0, atol=1e-12)
            np.testing.assert_allclose(b, bound, rtol=0, atol=1e-12)
            continue
        u = rng.normal(size=2)
        fd = (h(p + EPS * u, t) - h(p - EPS * u, t)) / (2 * EPS)
        scale = 1.0 + np.linalg.norm(G) * np.linalg.norm(u)
        assert abs(-G @ u - fd) <= 1e-6 * scale, (kind, idx, -G @ u, fd)
        h_t = (h(p, t + EPS) - h(p, t - EPS)) / (2 * EPS)
        want = share * _kappa(ctrl.class_k, ctrl.gain, h(p, t) - shift) + h_t
        assert abs(b - want) <= 1e-6 * (1.0 + abs(want)), (kind, idx, b, want)
    return {int(k) for k, *_ in rows}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_full_rows_are_the_barriers_derivatives(name):
    kinds = set()
    step = None
    rng = np.random.default_rng(5)
    for env, state, u_ref in _states(SCENARIOS[name](), failure_rate=0.1):
        step = step or _fused(env)
        full = step.filter(state, u_ref, full=True)
        np.testing.assert_array_equal(
            full.problem.u_ref, np.where(state.failed[..., None], 0.0, u_ref).reshape(-1, 2)
        )
        np.testing.assert_array_equal(full.problem.v_max, np.tile(env.world.disc, len(state.t)))
        for e in range(len(state.t)):
            for i in range(env.n_robots):
                kinds |= _check_robot(env.world, step.consts, state, full.problem, e, i, rng)
        # the kernel's inline solve is the one exact solver on the same rows
        res = solve_exact(full.problem)
        np.testing.assert_allclose(full.u, res.u, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(full.status, res.status)
        np.testing.assert_allclose(full.max_slack(), res.max_slack(), rtol=0, atol=1e-12)
        size = full.problem.size
        assert [full.relaxed_rows(p) for p in range(size)] == [
            res.relaxed_rows(p) for p in range(size)
        ]
        # the summary result answers the same per-robot questions without the rows
        summary = step.filter(state, u_ref)
        assert summary.problem.b.shape == (size, 0)
        np.testing.assert_array_equal(summary.u, full.u)
        np.testing.assert_array_equal(summary.status, full.status)
        np.testing.assert_array_equal(summary.max_slack(), full.max_slack())
        np.testing.assert_array_equal(summary.relaxed_kinds(), full.relaxed_kinds())
        m = env.world.n_tasks
        np.testing.assert_array_equal(summary.relaxed_tasks(m), full.relaxed_tasks(m))
    expected = {RowKind.ROBOT, RowKind.CONNECTIVITY, RowKind.DEADLINE}
    if name == "paper_s1_unicycle":
        expected.add(RowKind.INPUT)
    if name == "moving_obstacle":
        expected = {RowKind.OBSTACLE, RowKind.DEADLINE}
    assert expected <= kinds


def _blocked_states():
    """States of ``blocked(0)`` standing still in velocity mode, from before to after the
    blocked robot starts relaxing its deadline row (about step 181)."""
    env = BatchedEnv(families.blocked(0), 2, action_mode="velocity")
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
    rng = np.random.default_rng(6)
    for _, state, u_ref in states:
        got = exact.filter(state, u_ref, full=True)
        seen.update(int(s) for s in got.status)
        res = qp.filter(state, u_ref)
        assert set(res.status.tolist()) <= {FilterStatus.OK, FilterStatus.RELAXED}
        np.testing.assert_array_equal(res.status, got.status)
        # qpsolvers' disc is a polygon: within its documented bound of the exact answer
        disc = env.world.disc.max()
        assert np.max(np.linalg.norm(res.u - got.u, axis=-1)) <= POLYGON_BOUND * disc + 1e-6
        assert res.problem.b.shape[1] > 0  # qpsolvers always returns its rows
        wish = rng.uniform(-40.0, 40.0, u_ref.shape)
        got_off = off.filter(state, wish)
        assert np.all(got_off.status == FilterStatus.OFF) and got_off.slack.shape[1] == 0
        speed = np.linalg.norm(wish, axis=-1, keepdims=True)
        clipped = wish * np.minimum(1.0, env.world.disc[None, :, None] / speed)
        clipped[state.failed] = 0.0
        np.testing.assert_allclose(got_off.u, clipped.reshape(-1, 2), rtol=0, atol=1e-12)
        assert not np.any(got_off.relaxed_kinds())
    assert {FilterStatus.OK, FilterStatus.RELAXED} <= seen
    with pytest.raises(ValueError, match="kept no rows"):
        exact.filter(state, u_ref).relaxed_rows(0)


def test_non_finite_reference_is_invalid_input_not_an_exception():
    env = BatchedEnv("paper_s1", 1)
    state = env.reset(seed=0).state
    u_ref = np.zeros((1, env.n_robots, 2))
    u_ref[0, 2, 1] = np.inf
    for backend in ("exact", "off"):
        res = _fused(env, backend).filter(state, u_ref)
        assert res.status[2] == FilterStatus.INVALID_INPUT and np.all(np.isnan(res.u[2]))
        assert np.all(np.delete(res.status, 2) != FilterStatus.INVALID_INPUT)
