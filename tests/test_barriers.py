"""Eq. 6's barrier as the kernels compute it; the coverage utility (class-K: tests/test_classk.py).

Every row kind's normal and right-hand side is checked against finite differences of its
barrier in tests/test_fused_rows.py; this file checks the kernels' own pieces directly.
"""

from typing import NamedTuple

import numpy as np
import pytest

from splitcbf_env.core.coverage import coverage
from splitcbf_env.fused.barriers import deadline_value

EPS = 1e-5


def fd_grad(fn, x):
    """Central differences of a scalar-per-robot function over x (1, N, 2)."""
    grads = np.zeros((*fn(x).shape, 2))
    for k in range(2):
        dx = np.zeros_like(x)
        dx[..., k] = EPS
        grads[..., k] = (fn(x + dx) - fn(x - dx)) / (2 * EPS)
    return grads


class Tasks(NamedTuple):
    """The fields of ``Consts`` that eq. 6 reads."""

    task_center: np.ndarray
    task_radius: np.ndarray
    deadline: np.ndarray
    lookahead: np.ndarray
    speed: np.ndarray


def deadline(p, t, centers, radii, deadlines, speed, lookahead=None):
    """The kernel's eq. 6 at points p (N, 2): h (M, N) and the unit n (M, N, 2)."""
    m, n = len(deadlines), len(p)
    look = np.zeros(n) if lookahead is None else lookahead
    c = Tasks(*(np.asarray(a, float) for a in (centers, radii, deadlines, look, speed)))
    h, unit = np.empty((m, n)), np.empty((m, n, 2))
    for k in range(m):
        for i in range(n):
            h[k, i], unit[k, i, 0], unit[k, i, 1] = deadline_value(
                c, k, i, float(t), float(p[i, 0]), float(p[i, 1])
            )
    return h, unit


@pytest.mark.parametrize("seed", range(5))
def test_deadline_gradient_and_time_derivative(seed):
    """h = (t_m - t) - (|p - c_m| - r_m) / v: dh/dp = -n / v and dh/dt = -1 (docs/model.md §2)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 500, (4, 2))
    c, r, tm = rng.uniform(0, 500, (2, 2)), np.array([30.0, 50.0]), np.array([10.0, 20.0])
    v = rng.uniform(5, 20, 4)
    _h, n = deadline(p, 1.5, c, r, tm, v)
    grad = fd_grad(lambda y: deadline(y[0], 1.5, c, r, tm, v)[0][None], p[None])[0]
    np.testing.assert_allclose(grad, -n / v[None, :, None], atol=1e-7)
    dt = (deadline(p, 1.5 + EPS, c, r, tm, v)[0] - deadline(p, 1.5 - EPS, c, r, tm, v)[0]) / (
        2 * EPS
    )
    np.testing.assert_allclose(dt, -1.0, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0)


def test_deadline_safe_set_is_the_outer_circle():
    edge = 50.0 + 15.0 * 10.0
    h, _ = deadline(
        np.array([[edge, 0.0]]), 5.0, np.zeros((1, 2)), [50.0], [15.0], np.array([15.0])
    )
    assert abs(h[0, 0]) < 1e-12


def test_deadline_at_task_centre_is_finite():
    h, n = deadline(np.zeros((1, 2)), 0.0, np.zeros((1, 2)), np.ones(1), np.ones(1), np.ones(1))
    assert np.all(np.isfinite(h)) and np.all(n == 0)


def test_deadline_disc_shrinks_by_the_look_ahead():
    """A unicycle's task disc is r_m - l (docs/model.md §9.4): h drops by l / v."""
    rng = np.random.default_rng(7)
    p, c = rng.uniform(0, 500, (3, 2)), rng.uniform(0, 500, (2, 2))
    r, tm, v = np.array([40.0, 50.0]), np.array([10.0, 20.0]), np.full(3, 15.0)
    look = np.array([0.0, 5.0, 7.5])
    h, _ = deadline(p, 1.0, c, r, tm, v, look)
    h0, _ = deadline(p, 1.0, c, r, tm, v)
    np.testing.assert_allclose(h, h0 - look / v, rtol=0, atol=1e-12)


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
