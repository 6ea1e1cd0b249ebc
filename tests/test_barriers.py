"""Barrier values and gradients against central finite differences; class-K functions."""

import numpy as np
import pytest

from splitcbf_env.core.barriers import (
    class_k,
    connectivity_barrier,
    deadline_barrier,
    obstacle_barrier,
    robot_barrier,
)
from splitcbf_env.core.coverage import coverage

EPS = 1e-5


def fd_grad(fn, x):
    """Central differences of a scalar-per-robot function over x (1, N, 2)."""
    grads = np.zeros((*fn(x).shape, 2))
    for k in range(2):
        dx = np.zeros_like(x)
        dx[..., k] = EPS
        grads[..., k] = (fn(x + dx) - fn(x - dx)) / (2 * EPS)
    return grads


@pytest.mark.parametrize("seed", range(5))
def test_deadline_gradient_and_time_derivative(seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 500, (1, 4, 2))
    c, r, tm = rng.uniform(0, 500, (2, 2)), np.array([30.0, 50.0]), np.array([10.0, 20.0])
    v = rng.uniform(5, 20, 4)
    t = np.array([1.5])
    _h, n, grad = deadline_barrier(x, t, c, r, tm, v)
    fd = np.zeros_like(grad)
    for k in range(2):
        dx = np.zeros_like(x)
        dx[..., k] = EPS
        fd[..., k] = (
            deadline_barrier(x + dx, t, c, r, tm, v)[0]
            - deadline_barrier(x - dx, t, c, r, tm, v)[0]
        ) / (2 * EPS)
    np.testing.assert_allclose(grad, fd, atol=1e-7)
    dt = (
        deadline_barrier(x, t + EPS, c, r, tm, v)[0] - deadline_barrier(x, t - EPS, c, r, tm, v)[0]
    ) / (2 * EPS)
    np.testing.assert_allclose(dt, -1.0, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0)
    # h' = -1 - n.u/v <= 0, reaching 0 only at full speed straight in (docs/model.md §2)
    u = -v[None, None, :, None] * n
    np.testing.assert_allclose(-1 - np.sum(n * u, -1) / v, 0.0, atol=1e-12)


def test_deadline_safe_set_is_the_outer_circle():
    c, r, tm, v = np.array([[0.0, 0.0]]), np.array([50.0]), np.array([15.0]), np.array([15.0])
    t = np.array([5.0])
    edge = 50.0 + 15.0 * 10.0
    x = np.array([[[edge, 0.0]]])
    assert abs(deadline_barrier(x, t, c, r, tm, v)[0][0, 0, 0]) < 1e-12


def test_deadline_at_task_centre_is_finite():
    h, n, grad = deadline_barrier(
        np.zeros((1, 1, 2)), np.zeros(1), np.zeros((1, 2)), np.ones(1), np.ones(1), np.ones(1)
    )
    assert np.all(np.isfinite(h)) and np.all(n == 0) and np.all(grad == 0)


@pytest.mark.parametrize("seed", range(3))
def test_connectivity_obstacle_robot_gradients(seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 500, (1, 3, 2))
    rho = np.array([10.0, 15.0, 12.0])
    centre = np.array([250.0, 250.0])
    _, g_c = connectivity_barrier(x, centre, 400.0)
    np.testing.assert_allclose(
        g_c, fd_grad(lambda y: connectivity_barrier(y, centre, 400.0)[0], x), rtol=1e-6, atol=1e-6
    )
    oc, orad, ov = rng.uniform(0, 500, (1, 2, 2)), np.array([20.0, 5.0]), rng.normal(0, 5, (2, 2))
    _, g_o, _ = obstacle_barrier(x, rho, oc, orad, ov)
    np.testing.assert_allclose(
        g_o, fd_grad(lambda y: obstacle_barrier(y, rho, oc, orad, ov)[0], x), rtol=1e-6, atol=1e-5
    )
    _, g_r = robot_barrier(x, rho)
    for i in range(3):

        def h_i(y, i=i):
            moved = x.copy()
            moved[:, i] = y[:, 0]
            return robot_barrier(moved, rho)[0][:, i : i + 1, :]

        fd = fd_grad(h_i, x[:, i : i + 1])
        np.testing.assert_allclose(g_r[:, i : i + 1], fd, rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("seed", range(5))
def test_moving_obstacle_derivative_matches_finite_differences_along_the_motion(seed):
    """h(t) = |x(t) - o(t)|^2 - R^2 with x(t) = x + u t, o(t) = o + v t: h' = dh/dx u + dh/dt."""
    rng = np.random.default_rng(seed)
    x, u = rng.uniform(0, 500, (1, 3, 2)), rng.normal(0, 10, (1, 3, 2))
    o, v = rng.uniform(0, 500, (1, 4, 2)), rng.normal(0, 6, (4, 2))
    rho, r = rng.uniform(5, 20, 3), rng.uniform(5, 30, 4)

    def h_at(t):
        return obstacle_barrier(x + u * t, rho, o + v[None] * t, r, v)[0]

    _, grad, h_t = obstacle_barrier(x, rho, o, r, v)
    fd_t = (
        obstacle_barrier(x, rho, o + v * EPS, r, v)[0]
        - obstacle_barrier(x, rho, o - v * EPS, r, v)[0]
    ) / (2 * EPS)
    np.testing.assert_allclose(h_t, fd_t, rtol=1e-6, atol=1e-5)  # the obstacle's motion alone
    total = np.sum(grad * u[:, :, None, :], axis=-1) + h_t
    np.testing.assert_allclose(total, (h_at(EPS) - h_at(-EPS)) / (2 * EPS), rtol=1e-6, atol=1e-4)
    assert np.all(obstacle_barrier(x, rho, o, r, np.zeros((4, 2)))[2] == 0.0)  # still: no dh/dt


def test_deadline_barrier_takes_per_robot_radii():
    rng = np.random.default_rng(7)
    x, c = rng.uniform(0, 500, (1, 3, 2)), rng.uniform(0, 500, (2, 2))
    r, tm, v, t = np.array([40.0, 50.0]), np.array([10.0, 20.0]), np.full(3, 15.0), np.ones(1)
    shrink = np.array([0.0, 5.0, 7.5])
    h, _, _ = deadline_barrier(x, t, c, r[:, None] - shrink[None], tm, v)
    for i, s in enumerate(shrink):
        h_i, _, _ = deadline_barrier(x, t, c, r - s, tm, v)
        np.testing.assert_array_equal(h[..., i], h_i[..., i])


@pytest.mark.parametrize("seed", range(3))
def test_coverage_gradient(seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 200, (1, 3, 2))
    targets = rng.uniform(0, 200, (5, 2))
    weights = rng.random((1, 3, 5)) < 0.7
    _, grad = coverage(x, targets, weights, 40.0)
    np.testing.assert_allclose(
        grad, fd_grad(lambda y: coverage(y, targets, weights, 40.0)[0], x), rtol=1e-6, atol=1e-9
    )


def test_coverage_ignores_unweighted_targets():
    h, g = coverage(np.zeros((1, 1, 2)), np.ones((2, 2)), np.zeros((1, 1, 2), dtype=bool), 10.0)
    assert h[0, 0] == 0 and np.all(g == 0)


@pytest.mark.parametrize("name", ["linear", "quadratic", "cubic"])
def test_class_k_is_extended_class_k(name):
    r = np.linspace(-5, 5, 101)
    k = class_k(name, 2.0, r)
    assert k[50] == 0.0
    assert np.all(np.diff(k) > 0)
    np.testing.assert_allclose(k, -class_k(name, 2.0, -r))


def test_class_k_rejects_unknown():
    with pytest.raises(ValueError, match="square"):
        class_k("square", 1.0, np.zeros(1))
