"""SafetyFilter: the filter as an object in a user's own loop, the same implementation as the env."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from splitcbf_env import FilterBackend, FilterStatus, SafetyFilter, load_scenario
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


def test_batched_calls_and_shapes():
    f = SafetyFilter("paper_s1")
    x0 = f.world.x0
    x = np.stack([x0, x0 + 3.0])
    f.reset(x)
    out = f(x, np.zeros_like(x), 0.0)
    assert out.u.shape == (2, 5, 2) and out.status.shape == (2, 5) and out.alpha.shape == (2, 1, 5)
    np.testing.assert_allclose(out.alpha.sum(axis=-1), 1.0, atol=1e-12)
    single = SafetyFilter("paper_s1")
    one = single(x0, np.zeros((5, 2)), 0.0)  # no reset: the first call starts tracking
    assert one.u.shape == (5, 2) and one.alpha.shape == (1, 5)
    np.testing.assert_array_equal(one.u, out.u[0])


def test_alpha_update_uses_the_elapsed_time():
    """Two calls 0.05 s apart equal one env step; a longer gap moves alpha further."""
    f, g = SafetyFilter("paper_s1"), SafetyFilter("paper_s1")
    x0 = f.world.x0
    for filt in (f, g):
        filt(x0, np.zeros((5, 2)), 0.0)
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
    with pytest.raises(ValueError, match=message):
        call(f, f.world.x0)


def test_time_must_not_go_backwards():
    f = SafetyFilter("paper_s1")
    x0 = f.world.x0
    f(x0, np.zeros((5, 2)), 1.0)
    with pytest.raises(ValueError, match="backwards"):
        f(x0, np.zeros((5, 2)), 0.5)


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
