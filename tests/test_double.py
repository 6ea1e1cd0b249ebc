"""Double integrators (docs/model.md §9.8): exact integration, the HOCBF rows against finite
differences of psi, the acceleration and speed bounds, a mixed team, the built-in and its
PettingZoo check."""

from dataclasses import replace

import numpy as np
import pytest
from test_fused_rows import EPS, _expected_rows, _fused

from splitcbf_env import families, load_scenario
from splitcbf_env.config import Robot, ScenarioError
from splitcbf_env.envs.actions import clip_actions
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.errors import UsageError
from splitcbf_env.filter import SafetyFilter
from splitcbf_env.safety.problem import RowKind
from splitcbf_env.simulate import simulate

A_MAX = 30.0


SCENARIOS = {
    "paper_s1_double": lambda: load_scenario("paper_s1_double"),
    "paper_s2": lambda: families.as_double_integrators(load_scenario("paper_s2"), A_MAX),
    "moving_obstacle": lambda: families.as_double_integrators(families.crossing_paths(1), A_MAX),
    "mixed": lambda: families.as_double_integrators(load_scenario("paper_s1"), A_MAX, (0, 2, 4)),
}


def _rollout(scenario, steps=40, batch=3, seed=3):
    """(env, transition) of a rollout under seeded random actions."""
    env = BatchedEnv(scenario, batch, randomize=15.0)
    tr = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1)
    yield env, tr
    for _ in range(steps):
        action, _ = clip_actions(rng.uniform(-1.2, 1.2, (batch, env.n_robots, 2)))
        tr = env.step(action)
        yield env, tr


def test_a_max_is_validated():
    with pytest.raises(ScenarioError, match="a_max is required"):
        Robot(position=(0.0, 0.0), dynamics="double_integrator")
    with pytest.raises(ScenarioError, match="a_max is for double integrators only"):
        Robot(position=(0.0, 0.0), a_max=3.0)
    with pytest.raises(ScenarioError, match="a_max must be"):
        Robot(position=(0.0, 0.0), dynamics="double_integrator", a_max=-1.0)
    s = load_scenario("paper_s1_double")
    with pytest.raises(ScenarioError, match=r"robots\[0\].a_max \* dt must be < v_max"):
        replace(s, robots=(replace(s.robots[0], a_max=400.0), *s.robots[1:]))


def test_safety_filter_in_a_user_loop_reproduces_simulate():
    """x <- x + dt v + dt^2/2 a, v <- v + dt a and t = k dt in the user's loop, with the
    measured velocities passed at every call, give the pinned trajectory of `simulate`: the
    filter's ``u`` is the safe acceleration."""
    from splitcbf_env.simulate import baseline_reference

    scenario = load_scenario("paper_s1_double")
    traj, _ = simulate(scenario)
    f = SafetyFilter(scenario)
    x, v, dt = traj.x[0].copy(), np.zeros_like(traj.x[0]), scenario.dt
    f.reset(x)
    for k in range(scenario.steps):
        probe = f(x, np.zeros_like(x), k * dt, velocity=v)
        out = f(x, baseline_reference(f.world, probe.state), k * dt, velocity=v)
        np.testing.assert_allclose(out.u, traj.a[k], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(out.u_unicycle, out.u)
        x, v = x + dt * v + 0.5 * dt * dt * out.u, v + dt * out.u
    np.testing.assert_allclose(x, traj.x[-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(v, traj.v[-1], rtol=0, atol=1e-9)


def test_safety_filter_with_qpsolvers_answers_as_the_exact_backend():
    """``SafetyFilter`` on double integrators with qpsolvers (the kept rows and their
    tracking-law references solved outside, then the same motion kernel): the exact backend's
    accelerations to the error of its 128-gon disc of radius a_max, the same statuses."""
    from test_fused import TOL_QP, _same_answer

    filters = [SafetyFilter("paper_s1_double", backend) for backend in ("exact", "qpsolvers")]
    for f in filters:
        f.reset()
    world, rng = filters[0].world, np.random.default_rng(4)
    x, v, dt = world.x0.copy(), np.zeros_like(world.x0), world.dt
    for k in range(1, 40):
        u_nom = rng.uniform(-20.0, 20.0, x.shape)
        a, b = (f(x, u_nom, k * dt, velocity=v) for f in filters)
        _same_answer(a.status, b.status)
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=TOL_QP * A_MAX)
        np.testing.assert_allclose(b.alpha, a.alpha, rtol=0, atol=1e-9)
        x, v = x + dt * v + 0.5 * dt * dt * a.u, v + dt * a.u


def test_safety_filter_velocities_are_checked():
    f = SafetyFilter(SCENARIOS["mixed"]())  # robots 0, 2, 4 double integrators
    f.reset()
    x, u = f.world.x0, np.zeros_like(f.world.x0)
    with pytest.raises(UsageError, match="velocity is required"):
        f(x, u, 0.05)
    moving = np.zeros_like(x)
    moving[1] = (1.0, 0.0)
    with pytest.raises(UsageError, match=r"robots \[1\] are not double integrators"):
        f(x, u, 0.05, velocity=moving)
    with pytest.raises(UsageError, match="velocity must have shape"):
        f(x, u, 0.05, velocity=np.zeros(3))
    bad = np.zeros_like(x)
    bad[2, 1] = np.nan
    with pytest.raises(UsageError, match=r"velocity of robot 2 .* not finite"):
        f(x, u, 0.05, velocity=bad)
    with pytest.raises(UsageError, match="velocity has shape"):
        f.reset(np.stack([x, x]), velocity=np.zeros((3, 5, 2)))
    with pytest.raises(UsageError, match="not double integrators"):
        SafetyFilter("paper_s1").reset(velocity=np.ones((5, 2)))
    v = np.zeros_like(x)
    v[0] = (5.0, 0.0)
    f.reset(velocity=v)  # a double integrator already moving
    out = f(x + 0.05 * v, u, 0.05, velocity=v)
    assert out.u[0, 0] < 0.0  # the tracking law brakes it towards u_nominal = 0


@pytest.mark.parametrize("name", ["paper_s1_double", "mixed"])
def test_the_qpsolvers_backend_solves_the_high_order_rows_as_the_exact_solver_does(name):
    """qpsolvers (OSQP) solves the same HOCBF and speed rows for the same tracking-law reference
    as the exact solver: the same statuses, and accelerations equal to the error of its 128-gon
    disc of radius a_max (single integrators of the mixed team: of v_max)."""
    from test_fused import TOL_QP, _same_answer

    rng = np.random.default_rng(6)
    step = osqp = None
    for n_state, (env, tr) in enumerate(_rollout(SCENARIOS[name](), steps=30)):
        if n_state % 5:
            continue
        step, osqp = step or _fused(env), osqp or _fused(env, backend="qpsolvers")
        u_ref = rng.uniform(-20.0, 20.0, tr.state.x.shape)
        a, b = step.filter(tr.state, u_ref), osqp.filter(tr.state, u_ref)
        _same_answer(a.status, b.status)
        tol = TOL_QP * np.broadcast_to(env.world.disc, tr.state.failed.shape).reshape(-1, 1)
        assert np.all(np.abs(b.u - a.u) <= tol), np.max(np.abs(b.u - a.u))


def test_built_in_meets_its_deadline_and_integrates_exactly():
    scenario = load_scenario("paper_s1_double")
    traj, summary = simulate(scenario)
    assert all(task["satisfied"] and task["margin_met"] for task in summary["tasks"])
    assert summary["robot_collisions"] == summary["obstacle_collisions"] == 0
    dt = scenario.dt
    x, v, a = traj.x, traj.v, traj.a
    np.testing.assert_allclose(x[1:], x[:-1] + dt * v[:-1] + 0.5 * dt**2 * a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(v[1:], v[:-1] + dt * a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj.u, v[:-1] + 0.5 * dt * a, rtol=0, atol=1e-12)
    assert set(traj.arrays()) >= {"v", "a"} and traj.double.all()
    for robot, speed, accel in zip(
        summary["robots"],
        np.linalg.norm(v, axis=-1).max(0),
        np.linalg.norm(a, axis=-1).max(0),
        strict=True,
    ):
        assert robot["max_speed"] == speed <= 15.0 + 1e-9
        assert robot["max_accel"] == accel <= A_MAX + 1e-9
    assert "v" not in simulate(load_scenario("paper_s1"))[0].arrays()


def test_one_step_by_hand():
    env = BatchedEnv(load_scenario("paper_s1_double"), 1, action_mode="velocity")
    tr = env.reset(seed=0)
    x0 = tr.state.x[0].copy()
    for _ in range(2):  # the second step starts from a velocity
        v0 = tr.state.v[0].copy()
        tr = env.step(np.full((1, 5, 2), 0.2))
        a = (tr.state.v[0] - v0) / 0.05  # the held acceleration
        np.testing.assert_allclose(tr.state.x[0], x0 + 0.05 * v0 + 0.00125 * a, atol=1e-9)
        np.testing.assert_allclose(tr.info["u_safe"][0], v0 + 0.025 * a, atol=1e-9)
        x0 = tr.state.x[0].copy()
    # far from everything the filter passes the tracking law a = k_v (u_ref - v) untouched
    np.testing.assert_allclose(a, 4.0 * (3.0 - v0), atol=1e-9)


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_bounds_hold_over_seeded_episodes(name):
    scenario = SCENARIOS[name]()
    double = np.array([r.dynamics == "double_integrator" for r in scenario.robots])
    v_max = np.array([r.v_max for r in scenario.robots])
    v_old = None
    for _, tr in _rollout(scenario, steps=60):
        speed = np.linalg.norm(tr.state.v, axis=-1)
        assert np.all(speed <= v_max + 1e-9)
        assert np.all(speed[:, ~double] == 0.0)
        if v_old is not None:  # the held acceleration (v' - v) / dt
            accel = np.linalg.norm(tr.state.v - v_old, axis=-1) / scenario.dt
            assert np.all(accel <= A_MAX * (1 + 1e-9))
        v_old = tr.state.v.copy()


def _flow(q, w, a, tau):
    return q + tau * w + 0.5 * tau**2 * a


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_hocbf_rows_are_psi_derivatives(name):
    """b - G a = psi_1' + k_2 psi_1 (one robot's barriers, its share for a pair) along the exact
    flow, from finite differences of h; G = -dh/dp."""
    rng = np.random.default_rng(5)
    step, kinds = None, set()
    scenario = SCENARIOS[name]()
    k1, k2 = scenario.controller.hocbf_k1, scenario.controller.hocbf_k2
    for n_state, (env, tr) in enumerate(_rollout(scenario, steps=24)):
        if n_state % 6:
            continue
        state = tr.state
        step = step or _fused(env)
        u_ref = rng.uniform(-20.0, 20.0, state.x.shape)
        problem = step.filter(state, u_ref, full=True).problem
        n = env.n_robots
        for e in range(len(state.t)):
            for i in np.flatnonzero(env.world.accel > 0.0):
                expected = _expected_rows(env.world, state, e, i)
                if not expected:
                    continue
                rows, p, t = expected
                r_ = e * n + i
                valid = np.flatnonzero(problem.valid[r_])
                speed_rows = valid[problem.kind[r_, valid] == RowKind.INPUT]
                assert len(speed_rows) == 1  # the model's speed row, before the deadlines
                valid = valid[problem.kind[r_, valid] != RowKind.INPUT]
                w = state.v[e, i]
                for r, (kind, idx, _, _, share, h, shift) in zip(valid, rows, strict=True):
                    kinds.add(int(kind))
                    G, b = problem.G[r_, r], problem.b[r_, r]
                    a = rng.normal(size=2) * A_MAX if kind != RowKind.ROBOT else np.zeros(2)
                    w_j = state.v[e, idx] if kind == RowKind.ROBOT else np.zeros(2)

                    def along(tau, h=h, a=a, rel=w - w_j, p=p, t=t, shift=shift):
                        return h(_flow(p, rel, a, tau), t + tau) - shift  # j drifts with v_j

                    eps = 1e-3
                    d1 = (along(eps) - along(-eps)) / (2 * eps)
                    d2 = (along(eps) - 2 * along(0.0) + along(-eps)) / eps**2
                    want = d2 + (k1 + k2) * d1 + k1 * k2 * along(0.0)
                    got = (b - G @ a) / share
                    assert abs(got - want) <= 1e-4 * (1.0 + abs(want)), (kind, idx, got, want)
                    u = rng.normal(size=2)
                    fd = (h(p + EPS * u, t) - h(p - EPS * u, t)) / (2 * EPS)
                    assert abs(-G @ u - fd) <= 1e-6 * (1.0 + np.linalg.norm(G)), (kind, idx)
    assert {int(RowKind.DEADLINE)} <= kinds


@pytest.mark.parametrize("seed", [0, 15])
def test_double_integrators_in_single_file_keep_apart(seed):
    """The corridor variants where double integrators in single file touched (gap down to
    -1.3e-3) under the unpadded HOCBF rows: with the pad a_max dt^2 / 2 (docs/model.md §9.8)
    no robot-step has a body overlapping a teammate, an obstacle or a wall."""
    from benchmarks.walls import START, variant

    scenario = families.as_double_integrators(variant(seed), a_max=A_MAX)
    _, summary = simulate(scenario, seed=seed, randomize=START)
    assert summary["robot_collisions"] == summary["obstacle_collisions"] == 0
    assert summary["min_robot_clearance"] > 0.0 and summary["min_obstacle_clearance"] > 0.0
    assert all(t["satisfied"] for t in summary["tasks"])


def test_a_robot_too_fast_to_stop_before_a_wall_is_reported_as_relaxed():
    """An infeasible start (issue 18's "must hold"): a double integrator 2 from a wall at full
    speed towards it needs v^2 / (2 a_max) = 3.75 to stop; the wall row yields to |a| <= a_max,
    and every step at which it is relaxed says so (status ``relaxed``, the row named) before and
    while the body crosses the wall: never a silent penetration."""
    from splitcbf_env.config import Wall
    from splitcbf_env.safety.problem import FilterStatus

    base = load_scenario("paper_s1_double")
    wall_x = base.robots[0].position[0] + base.robots[0].radius + 2.0
    f = SafetyFilter(replace(base, walls=(Wall(start=(wall_x, 300.0), end=(wall_x, 400.0)),)))
    x, v, dt = f.world.x0.copy(), np.zeros_like(f.world.x0), base.dt
    v[0] = (base.robots[0].v_max, 0.0)
    f.reset(x, velocity=v)
    u_nom = np.zeros_like(x)
    u_nom[0] = v[0]  # keep pushing into the wall
    gaps, relaxed = [], []
    for k in range(1, 30):
        out = f(x, u_nom, k * dt, velocity=v)
        relaxed.append(out.status[0] == FilterStatus.RELAXED)
        if relaxed[-1]:
            assert "wall[0]" in out.result.relaxed_rows(0)
        x, v = x + dt * v + 0.5 * dt * dt * out.u, v + dt * out.u
        gaps.append(wall_x - x[0, 0] - base.robots[0].radius)
    crossed = np.flatnonzero(np.array(gaps) < 0.0)
    assert crossed.size  # it cannot stop in time
    assert all(relaxed[k] for k in range(crossed[0] + 1))  # every step until it crossed
    assert min(gaps) > -2.0 and v[0, 0] <= 1e-9  # it braked at a_max: stopped, past the wall


def test_a_double_integrator_observes_its_current_velocity():
    """The observation's velocity group: a double integrator's state v[k+1] / v_max (which
    differs from the step's applied mean velocity by dt a / 2), the others' applied velocity."""
    double = np.array([r.dynamics == "double_integrator" for r in SCENARIOS["mixed"]().robots])
    apart = 0
    for env, tr in _rollout(SCENARIOS["mixed"](), steps=15):
        if tr.step is None:
            continue
        seen = env.layout.group(tr.obs, "velocity")[..., 0, :]  # (B, N, 2)
        want = np.where(double[None, :, None], tr.state.v, tr.step.u)
        want = np.clip(want / env.world.v_max[None, :, None], -1.0, 1.0).astype(np.float32)
        np.testing.assert_allclose(seen, want, rtol=0, atol=1e-6)
        apart += np.sum(np.abs(tr.state.v - tr.step.u)[:, double] > 1e-3)
    assert apart > 0  # the two velocities differ, so the test tells them apart


def test_pettingzoo_parallel_api():
    from pettingzoo.test import parallel_api_test

    from splitcbf_env import parallel_env

    parallel_api_test(parallel_env("paper_s1_double"), num_cycles=40)


def test_family_transform_and_its_benchmark():
    """``families.as_double_integrators`` changes the dynamics alone; ``benchmarks/double.py``
    measures its bounds from the recorded v and a (docs/results.md, "Double integrators")."""
    from benchmarks.double import measure

    s = families.unblocked(3)
    d = families.as_double_integrators(s, a_max=A_MAX)
    assert d.name == "unblocked_3_double" and d.tasks == s.tasks and d.obstacles == s.obstacles
    for r, q in zip(s.robots, d.robots, strict=True):
        assert (q.position, q.radius, q.v_max) == (r.position, r.radius, r.v_max)
        assert q.dynamics == "double_integrator" and q.a_max == A_MAX
    mixed = families.as_double_integrators(s, A_MAX, robots=(1,))
    assert [r.dynamics for r in mixed.robots][:3] == [
        "single_integrator",
        "double_integrator",
        "single_integrator",
    ]
    assert mixed.robots[0] is s.robots[0] and mixed.robots[1] == d.robots[1]
    r = measure("unblocked", 2, double=True)
    assert r["scenarios"] == 2 and r["robot_collisions"] == r["obstacle_collisions"] == 0
    assert 0.9 < r["max_speed_ratio"] <= 1.0 + 1e-9 and 0.9 < r["max_accel_ratio"] <= 1.0 + 1e-9
