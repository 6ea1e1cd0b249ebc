"""SafetyFilter: the filter as an object in a user's own loop, the same implementation as the env."""

import pickle
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from splitcbf_env import FilterBackend, FilterStatus, SafetyFilter, load_scenario
from splitcbf_env.config import Communication
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.fused.advance import advance_at
from splitcbf_env.fused.layout import allocate, pack, to_state
from splitcbf_env.safety.qp_backend import POLYGON_BOUND
from splitcbf_env.simulate import baseline_reference, simulate

ROOT = Path(__file__).resolve().parents[1]


def test_user_loop_with_exact_integration_reproduces_simulate():
    """x <- x + dt u and t = k dt in the user's loop give the pinned trajectory of `simulate`.

    t - t_prev is dt only to rounding, which the filter absorbs. (An accumulated clock t += dt
    differs from k dt by ~1e-16, which can flip eq. 10's gamma for a 1e-17 coefficient: see
    docs/model.md §3.) The CBF baseline's reference needs the filter's state at (x, t).
    """
    scenario = load_scenario("paper_s2")
    traj, _ = simulate(scenario)
    f = SafetyFilter(scenario)
    x, t = traj.x[0].copy(), 0.0
    f.reset(x)
    for k in range(scenario.steps):
        probe = f(x, np.zeros_like(x), t)  # update the state at (x, t) first
        out = f(x, baseline_reference(f.world, probe.state), t)
        np.testing.assert_allclose(out.u, traj.u[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(out.alpha, traj.alpha[k], rtol=0, atol=1e-9)
        x, t = x + scenario.dt * out.u, (k + 1) * scenario.dt
    np.testing.assert_allclose(x, traj.x[-1], rtol=0, atol=1e-9)


def test_a_pickled_filter_goes_on_as_the_original():
    """Mid-loop, a pickled ``SafetyFilter`` (its compiled entry points are not pickled, found
    again on the next call) answers every later call as the original does, bit for bit."""
    f = SafetyFilter("paper_s1")
    f.reset()
    x, dt = f.world.x0.copy(), f.world.dt
    rng = np.random.default_rng(3)
    for k in range(5):
        x = x + dt * f(x, rng.uniform(-20.0, 20.0, x.shape), k * dt).u
    twin = pickle.loads(pickle.dumps(f))
    for k in range(5, 15):
        u_nom = rng.uniform(-20.0, 20.0, x.shape)
        a, b = f(x, u_nom, k * dt), twin(x, u_nom, k * dt)
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.alpha, b.alpha)
        x = x + dt * a.u


def test_positions_moved_at_the_same_time_are_filtered_where_they_are():
    """A call whose time did not advance but whose positions moved filters at the new positions
    (events there, eq. 10 with a zero step), as a copy of a batch whose time did not advance."""
    f = SafetyFilter("paper_s1")
    f.reset()
    x, u = f.world.x0.copy(), np.tile([[15.0, 0.0]], (5, 1))
    before = f(x, u, 0.0)
    np.testing.assert_array_equal(before.u, u)  # nothing near: the nominal passes
    moved = x.copy()
    moved[1] = x[0] + (21.0, 0.0)  # robot 1 just ahead of robot 0, both heading east
    out = f(moved, u, 0.0)
    np.testing.assert_array_equal(out.state.x[0], moved)
    assert out.u[0, 0] < 15.0  # robot 0 brakes behind robot 1
    np.testing.assert_allclose(out.alpha, before.alpha, rtol=0, atol=1e-12)  # no time: no update


def test_batched_calls_and_shapes():
    f = SafetyFilter("paper_s1")
    x0 = f.world.x0
    x = np.stack([x0, x0 + 3.0])
    f.reset(x)
    out = f(x, np.zeros_like(x), 0.0)
    assert out.u.shape == (2, 5, 2) and out.status.shape == (2, 5) and out.alpha.shape == (2, 1, 5)
    np.testing.assert_allclose(out.alpha.sum(axis=-1), 1.0, atol=1e-12)
    single = SafetyFilter("paper_s1")
    single.reset(x0)
    one = single(x0, np.zeros((5, 2)), 0.0)
    assert one.u.shape == (5, 2) and one.alpha.shape == (1, 5)
    np.testing.assert_array_equal(one.u, out.u[0])


def test_alpha_update_uses_the_elapsed_time():
    """Two calls 0.05 s apart equal one env step; a longer gap moves alpha further."""
    f, g = SafetyFilter("paper_s1"), SafetyFilter("paper_s1")
    x0 = f.world.x0
    for filt in (f, g):
        filt.reset(x0)
    a = f(x0, np.zeros((5, 2)), 0.05).alpha
    b = g(x0, np.zeros((5, 2)), 0.5).alpha
    assert np.all(np.abs(b - a) >= 0.0) and not np.allclose(a, b)
    np.testing.assert_allclose(a.sum(), 1.0, atol=1e-12)
    np.testing.assert_allclose(b.sum(), 1.0, atol=1e-12)


def test_noisy_loop_keeps_speed_and_alpha_invariants():
    f = SafetyFilter("multi_task")
    rng = np.random.default_rng(1)
    x = f.world.x0.copy()
    v = f.world.v_max
    f.reset(x)
    for k in range(300):
        u_nom = rng.uniform(-2, 2, x.shape) * v[:, None]
        out = f(x, u_nom, 0.05 * k)
        assert np.all(np.linalg.norm(out.u, axis=-1) <= v * (1 + 1e-9))
        assert np.all((out.alpha >= 0) & (out.alpha <= 1))
        pending = ~(f.state.satisfied | f.state.missed)[0]
        serving = (out.h >= 0).any(axis=-1) & pending
        np.testing.assert_allclose(out.alpha.sum(axis=-1)[serving], 1.0, atol=1e-9)
        assert np.all(out.status != FilterStatus.INVALID_INPUT)
        x = x + 0.05 * out.u + rng.normal(0, 0.05, x.shape)


def test_backend_is_one_object():
    assert SafetyFilter("paper_s1", FilterBackend("qpsolvers", "osqp")).backend.solver == "osqp"
    off = SafetyFilter("paper_s1", "off")
    off.reset()
    out = off(off.world.x0, np.full((5, 2), 100.0), 0.0)
    assert np.all(out.status == FilterStatus.OFF)
    np.testing.assert_allclose(np.linalg.norm(out.u, axis=-1), 15.0)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda f, x: f(x[:3], np.zeros((3, 2)), 0.0), r"positions must have shape \(5, 2\)"),
        (lambda f, x: f(x, np.zeros((4, 2)), 0.0), "u_nominal must have shape"),
        (lambda f, x: f(x, np.full((5, 2), np.nan), 0.0), "u_nominal of robot 0.*not finite"),
        (lambda f, x: f(np.where(x > 300, np.inf, x), np.zeros((5, 2)), 0.0), "positions of"),
    ],
)
def test_bad_input_is_named(call, message):
    f = SafetyFilter("paper_s1")
    f.reset()
    with pytest.raises(ValueError, match=message):
        call(f, f.world.x0)


def test_time_must_not_go_backwards():
    f = SafetyFilter("paper_s1")
    x0 = f.world.x0
    f.reset(x0, 1.0)
    with pytest.raises(ValueError, match="backwards"):
        f(x0, np.zeros((5, 2)), 0.5)


def _near_obstacle():
    """paper_s2 with robot 1 0.5 from the obstacle's surface, driven at it at full speed."""
    f = SafetyFilter("paper_s2")
    x = f.world.x0.copy()
    x[1] = (215.0, 340.5)  # obstacle (215, 300), radius 25; robot radius 15
    u = np.zeros((5, 2))
    u[1] = (0.0, -15.0)
    f.reset(x, 0.0)
    return f, x, u


def test_a_valid_call_next_to_an_obstacle_is_filtered():
    f, x, u = _near_obstacle()
    out = f(x, u, 0.05)
    np.testing.assert_allclose(out.u[1], (0.0, -40.25 / 81.0), atol=1e-9)  # kappa(h) / 2|x - o|
    assert np.all(out.status == FilterStatus.OK)


@pytest.mark.parametrize(
    ("t", "message"),
    [
        (np.nan, "t must be finite"),
        (np.inf, "t must be finite"),
        (-np.inf, "t must be finite"),
        (1j, "t must be real numbers"),
        ("0.05", "t must be real numbers"),
        (True, "t must be real numbers"),
        (None, "t must be real numbers"),
        ([0.05, 0.1], r"t must be a number or have shape \(1,\)"),
        (np.zeros((1, 1)), r"t must be a number or have shape \(1,\)"),
    ],
)
def test_bad_time_is_refused(t, message):
    """A NaN time used to return the nominal velocity with status OK (0.25 into the obstacle)."""
    f, x, u = _near_obstacle()
    with pytest.raises(ValueError, match=message):
        f(x, u, t)
    with pytest.raises(ValueError, match=message):
        f.reset(x, t)
    assert f(x, u, 0.05).u[1, 1] > -0.5  # the refused calls left the state as it was


def test_a_call_before_reset_is_refused():
    f = SafetyFilter("paper_s1")
    with pytest.raises(RuntimeError, match=r"call reset\(positions, t\) before"):
        f(f.world.x0, np.zeros((5, 2)), 0.0)
    f.reset()
    with pytest.raises(ValueError, match=r"positions have shape \(2, 5, 2\), but reset tracks"):
        f(np.stack([f.world.x0] * 2), np.zeros((2, 5, 2)), 0.0)


@pytest.mark.parametrize(
    ("move", "message"),
    [
        ({2: (40.0, 350.0)}, r"robots 0 and 2 overlap \(batch 0\): surface gap -20"),
        (
            {1: (215.0, 330.0)},
            r"robot 1 is inside obstacle 0 at t = 0 \(batch 0\): surface gap -10",
        ),
    ],
)
def test_overlapping_starts_are_refused(move, message):
    f = SafetyFilter("paper_s2")
    x = f.world.x0.copy()
    for robot, position in move.items():
        x[robot] = position
    with pytest.raises(ValueError, match=message):
        f.reset(x)
    with pytest.raises(RuntimeError, match="call reset"):  # nothing is tracked
        f(x, np.zeros((5, 2)), 0.0)


def test_unicycle_headings_are_checked():
    f = SafetyFilter("paper_s1_unicycle")
    x = f.world.x0
    with pytest.raises(ValueError, match="heading is not finite"):
        f.reset(x, 0.0, np.full(5, np.nan))
    with pytest.raises(ValueError, match=r"heading must have shape \(5,\) or \(1, 5\)"):
        f.reset(x, 0.0, np.zeros(3))
    f.reset(x, 0.0, f.world.heading0)
    with pytest.raises(ValueError, match="heading must be real numbers"):
        f(x, np.zeros((5, 2)), 0.05, heading=np.full(5, "a"))


def test_explicit_step_length():
    """``dt`` is eq. 10's Euler step when time advanced; the elapsed time otherwise."""
    f, g, h = (SafetyFilter("paper_s1") for _ in range(3))
    for filt in (f, g, h):
        filt.reset()
    u = np.zeros((5, 2))
    x = f.world.x0
    same = f(x, u, 0.05, dt=0.05).alpha
    np.testing.assert_array_equal(same, g(x, u, 0.05).alpha)
    short = h(x, u, 0.5, dt=0.05).alpha
    start = SafetyFilter("paper_s1")
    start.reset(x)
    consts = pack(
        start.world, velocity_mode=True, observation=ObservationConfig(), reward=RewardConfig()
    )
    new, out = allocate(consts, 1)  # the kernels' update with one Euler step of 0.05
    state = to_state(start.state)
    advance_at(
        consts, state, x[None], state.heading, state.v, np.array([0.5]), np.array([0.05]), out, new
    )
    np.testing.assert_array_equal(short, new.alpha[0])
    assert not np.allclose(short, g(x, u, 0.5).alpha)
    np.testing.assert_array_equal(h(x, u, 0.5, dt=1.0).alpha, short)  # same t: no update
    for bad, message in ((0.0, "dt must be > 0"), (-0.05, "dt must be > 0"), (np.nan, "finite")):
        with pytest.raises(ValueError, match=message):
            h(x, u, 0.6, dt=bad)


@pytest.mark.parametrize(
    ("backend", "message"),
    [(FilterBackend, "backend must be one of"), (None, "backend must be")],
)
def test_bad_backends_are_named(backend, message):
    with pytest.raises((TypeError, ValueError), match=message):
        SafetyFilter("paper_s1", "gpu" if backend is FilterBackend else 3)
    with pytest.raises(ValueError, match="solver 'nosuch' is not installed"):
        FilterBackend("qpsolvers", "nosuch")


def test_example_runs():
    out = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "filter_loop.py")],
        check=True,
        capture_output=True,
        text=True,
    )
    assert "task satisfied: True" in out.stdout


def _failure_with_links():
    return replace(load_scenario("failure"), communication=Communication(range=150.0, dropout=0.3))


@pytest.mark.parametrize(
    "make",
    [
        lambda: load_scenario("paper_s1"),
        lambda: load_scenario("paper_s1_unicycle"),
        _failure_with_links,
    ],
    ids=["paper_s1", "paper_s1_unicycle", "failure+communication"],
)
def test_batched_calls_equal_calls_per_copy(make):
    """100 calls on a user's irregular clock (repeated times, explicit dt, two copies with their
    own times): the two-copy call gives each one-copy filter's answer and state, and the
    qpsolvers backend's answer within its polygon's documented bound."""
    scenario = make()
    fast, slow = SafetyFilter(scenario), [SafetyFilter(scenario) for _ in range(2)]
    qp = [SafetyFilter(scenario, "qpsolvers") for _ in range(2)]
    rng = np.random.default_rng(7)
    x0 = fast.world.x0
    x = np.stack([x0, x0 + rng.normal(0.0, 2.0, x0.shape)])
    heading, t = np.stack([fast.world.heading0] * 2), np.zeros(2)
    fast.reset(x, t, heading)
    for e, filt in enumerate(slow + qp):
        filt.reset(x[e % 2], t[e % 2], heading[e % 2])
    v_max = fast.world.v_max[:, None]
    seen = np.zeros(3, dtype=int)  # live robots the filter moved off u_nom, satisfied, failed
    for k in range(100):
        # a call that advances one copy advances both (eq. 10 with dt 0 for the other), so the
        # copies' own times advance together or not at all to match a filter per copy
        t = t + scenario.dt * rng.choice([0.3, 1.0, 1.7], size=2) * (k % 4 != 1)
        dt = scenario.dt * rng.uniform(0.5, 2.0, 2) if k % 3 == 0 else None
        inward = x.mean(axis=1, keepdims=True) - x  # robots pressed together: rows bind
        inward /= np.linalg.norm(inward, axis=-1, keepdims=True)
        u_nom = (inward + rng.uniform(-0.5, 0.5, x.shape)) * v_max
        a = fast(x, u_nom, t, heading, dt)
        for e, filt in enumerate(slow):
            b = filt(x[e], u_nom[e], t[e], heading[e], None if dt is None else dt[e])
            c = qp[e](x[e], u_nom[e], t[e], heading[e], None if dt is None else dt[e])
            bound = POLYGON_BOUND * v_max[:, 0] + 1e-6
            assert np.all(np.linalg.norm(c.u - b.u, axis=-1) <= bound)
            np.testing.assert_allclose(c.alpha, b.alpha, 0, 1e-9)
            for name in ("u", "u_unicycle", "slack", "alpha", "h"):
                got, want = getattr(a, name)[e], getattr(b, name)
                np.testing.assert_allclose(got, want, 0, 1e-9, err_msg=name)
            np.testing.assert_array_equal(a.status[e], b.status)
            for name in ("k", "t", "satisfied", "missed", "failed", "detected", "warning", "held"):
                got, want = getattr(a.state, name)[e], getattr(b.state, name)[0]
                np.testing.assert_allclose(got, want, 0, 1e-9, err_msg=name)
            n = fast.world.n_robots
            np.testing.assert_allclose(a.result.u[e * n : (e + 1) * n], b.result.u, 0, 1e-9)
        changed = np.linalg.norm(a.u - u_nom, axis=-1) > 1e-6 * v_max[:, 0]
        seen += [np.sum(changed & ~a.state.failed), a.state.satisfied.sum(), a.state.failed.sum()]
        x = x + scenario.dt * a.u + rng.normal(0.0, 0.05, x.shape)
        heading = heading + scenario.dt * np.nan_to_num(a.u_unicycle[..., 1])
    # the filter acted; at a repeated time the positions had moved, so every call updated there
    assert seen[0] > 100 and a.state.k.min() == 100
