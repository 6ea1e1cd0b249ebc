"""The filter QP: exact solver against qpsolvers oracles, invariants, relaxation, degenerate input."""

import numpy as np
import pytest
import qpsolvers

from splitcbf_env.safety.exact import solve_exact
from splitcbf_env.safety.problem import FilterProblem, FilterStatus, RowKind
from splitcbf_env.safety.qp_backend import POLYGON_BOUND, POLYGON_ERROR, solve_qpsolvers

V = 15.0

LEVEL = np.array([kind.level for kind in RowKind])


def make_problem(u_ref, G, b, kind=None, v=15.0):
    u_ref = np.atleast_2d(np.asarray(u_ref, float))
    G = np.asarray(G, float).reshape(len(u_ref), -1, 2)
    b = np.asarray(b, float).reshape(len(u_ref), -1)
    kind = np.full(b.shape, RowKind.OBSTACLE) if kind is None else np.asarray(kind).reshape(b.shape)
    return FilterProblem(
        u_ref=u_ref,
        v_max=np.full(len(u_ref), v),
        G=G,
        b=b,
        valid=np.ones(b.shape, bool),
        kind=kind,
        index=np.zeros(b.shape, int),
        weight=np.ones(b.shape),
        level=LEVEL[kind],
    )


def random_problems(seed, count, rows):
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, (count, rows))
    scale = rng.uniform(0.1, 10.0, (count, rows))
    G = np.stack([np.cos(ang), np.sin(ang)], -1) * scale[..., None]
    b = rng.uniform(-8.0, 15.0, (count, rows)) * scale
    return make_problem(rng.uniform(-30, 30, (count, 2)), G, b)


def feasible_set_check(problem, u, tol=1e-7):
    viol = np.einsum("prk,pk->pr", problem.G, u) - problem.b
    norm = np.linalg.norm(problem.G, axis=-1)
    return np.all(viol <= tol * (1 + norm), axis=-1) & (np.linalg.norm(u, axis=-1) <= 15 + 1e-9)


@pytest.mark.parametrize(("seed", "rows"), [(0, 1), (1, 2), (2, 3), (3, 5), (4, 8)])
def test_exact_matches_osqp_on_random_problems(seed, rows):
    problem = random_problems(seed, 600, rows)
    exact = solve_exact(problem)
    ok = exact.status == FilterStatus.OK
    assert ok.sum() > 100  # the sweep is mostly feasible, so the comparison is not vacuous
    sub = FilterProblem(*(getattr(problem, f)[ok] for f in problem.__slots__))
    ref = solve_qpsolvers(sub, "osqp")
    # OSQP occasionally stalls at eps 1e-9 (max_iter); that is reported as a fallback (a QP
    # failure), never returned as a solution
    solved = ref.status == FilterStatus.OK
    assert np.all(solved | (ref.status == FilterStatus.FALLBACK)) and solved.mean() >= 0.99
    assert_agree(exact.u[ok][solved], ref.u[solved])
    assert np.all(feasible_set_check(sub, exact.u[ok]))


def assert_agree(u_exact, u_poly):
    """Within the polygon's documented bound everywhere; to 1e-6 v where the disc is inactive."""
    err = np.linalg.norm(u_exact - u_poly, axis=-1)
    assert np.max(err) <= POLYGON_BOUND * V + 1e-6, np.max(err)
    assert np.all(np.linalg.norm(u_poly, axis=-1) <= V * (1 + POLYGON_ERROR) + 1e-6)
    inner = np.linalg.norm(u_exact, axis=-1) < V * (1 - 1e-3)
    inner &= np.linalg.norm(u_poly, axis=-1) < V * (1 - 1e-3)
    assert inner.sum() > 10
    assert np.max(err[inner]) <= 1e-6 * V, np.max(err[inner])


@pytest.mark.skipif("daqp" not in qpsolvers.available_solvers, reason="daqp not installed")
def test_exact_matches_a_second_solver():
    problem = random_problems(11, 400, 4)
    exact = solve_exact(problem)
    ok = exact.status == FilterStatus.OK
    sub = FilterProblem(*(getattr(problem, f)[ok] for f in problem.__slots__))
    ref = solve_qpsolvers(sub, "daqp")
    assert np.all(ref.status == FilterStatus.OK)  # an active-set solver: no iteration limit trouble
    assert_agree(exact.u[ok], ref.u)


@pytest.mark.parametrize("seed", range(5))
def test_solution_is_the_closest_feasible_point(seed):
    """Optimality without a solver: no feasible point of a fine polar grid is closer."""
    problem = random_problems(100 + seed, 50, 3)
    res = solve_exact(problem)
    r, a = np.meshgrid(np.linspace(0, 15, 151), np.linspace(0, 2 * np.pi, 721))
    grid = np.stack([r * np.cos(a), r * np.sin(a)], -1).reshape(-1, 2)
    for p in np.flatnonzero(res.status == FilterStatus.OK):
        feas = np.all(grid @ problem.G[p].T <= problem.b[p] + 1e-9, axis=-1)
        if feas.any():
            best = np.min(np.linalg.norm(grid[feas] - problem.u_ref[p], axis=-1))
            assert np.linalg.norm(res.u[p] - problem.u_ref[p]) <= best + 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_safe_input_is_left_unchanged(seed):
    problem = random_problems(200 + seed, 500, 4)
    inside = feasible_set_check(problem, problem.u_ref, tol=-1e-9)
    assert inside.sum() > 10
    res = solve_exact(problem)
    np.testing.assert_array_equal(res.u[inside], problem.u_ref[inside])
    assert np.all(res.status[inside] == FilterStatus.OK)


def test_speed_disc_is_exact_and_never_relaxed():
    res = solve_exact(make_problem([[100.0, 100.0]], np.zeros((1, 0, 2)), np.zeros((1, 0))))
    np.testing.assert_allclose(res.u[0], [15 / np.sqrt(2)] * 2)
    # an obstacle row demanding more than the disc allows gets relaxed, the disc holds
    res = solve_exact(make_problem([[0.0, 0.0]], [[1.0, 0.0]], [-20.0]))
    assert res.status[0] == FilterStatus.RELAXED and res.relaxed_rows(0) == ["obstacle[0]"]
    np.testing.assert_allclose(res.u[0], [-15.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(res.slack[0, 0], 5.0, atol=1e-9)


@pytest.mark.parametrize(
    ("low", "name"), [(RowKind.DEADLINE, "deadline[0]"), (RowKind.CONNECTIVITY, "connectivity[0]")]
)
def test_infeasible_relaxes_the_lower_priority_row_by_the_least_amount(low, name):
    # obstacle forbids moving right; the other row demands u_x >= 10
    problem = make_problem(
        [[5.0, 3.0]], [[1.0, 0.0], [-1.0, 0.0]], [0.0, -10.0], kind=[RowKind.OBSTACLE, low]
    )
    res = solve_exact(problem)
    assert res.status[0] == FilterStatus.RELAXED
    assert res.relaxed_rows(0) == [name]
    np.testing.assert_allclose(res.u[0], [0.0, 3.0], atol=1e-9)
    np.testing.assert_allclose(res.slack[0], [0.0, 10.0], atol=1e-9)
    assert np.all(np.isfinite(res.u))


def test_connectivity_outranks_deadline():
    problem = make_problem(
        [[0.0, 0.0]],
        [[1.0, 0.0], [-1.0, 0.0]],
        [0.0, -10.0],
        kind=[RowKind.CONNECTIVITY, RowKind.DEADLINE],
    )
    res = solve_exact(problem)
    assert res.relaxed_rows(0) == ["deadline[0]"]


def test_qpsolvers_backend_relaxes_the_same_way():
    problem = make_problem(
        [[5.0, 3.0]],
        [[1.0, 0.0], [-1.0, 0.0]],
        [0.0, -10.0],
        kind=[RowKind.OBSTACLE, RowKind.DEADLINE],
    )
    res = solve_qpsolvers(problem)
    assert res.status[0] == FilterStatus.RELAXED and res.relaxed_rows(0) == ["deadline[0]"]
    np.testing.assert_allclose(res.u[0], [0.0, 3.0], atol=1e-4)


def test_degenerate_inputs():
    # coincident rows, a target exactly on the boundary, a zero-length row that holds
    problem = make_problem(
        [[3.0, 0.0]] * 3,
        [[[1.0, 0.0], [1.0, 0.0]], [[1.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [1.0, 0.0]]],
        [[1.0, 1.0], [3.0, 5.0], [2.0, 1.0]],
    )
    res = solve_exact(problem)
    assert np.all(res.status == FilterStatus.OK)
    np.testing.assert_allclose(res.u, [[1.0, 0.0], [3.0, 0.0], [1.0, 0.0]], atol=1e-12)
    # a zero-length row that cannot hold is relaxed, not silently ignored
    res = solve_exact(make_problem([[1.0, 1.0]], [[0.0, 0.0]], [-1.0]))
    assert res.status[0] == FilterStatus.RELAXED and res.slack[0, 0] == 1.0
    np.testing.assert_allclose(res.u[0], [1.0, 1.0])
    # empty set from opposite half-planes: relaxed to the middle, both rows share the slack
    res = solve_exact(make_problem([[0.0, 4.0]], [[1.0, 0.0], [-1.0, 0.0]], [-2.0, -2.0]))
    assert res.status[0] == FilterStatus.RELAXED
    np.testing.assert_allclose(res.u[0], [0.0, 4.0], atol=1e-9)
    np.testing.assert_allclose(res.slack[0], [2.0, 2.0], atol=1e-9)
    # tangent to the disc: the only feasible point is on the boundary
    res = solve_exact(make_problem([[0.0, 0.0]], [[-1.0, 0.0]], [-15.0]))
    assert res.status[0] == FilterStatus.OK
    np.testing.assert_allclose(res.u[0], [15.0, 0.0], atol=1e-6)


def test_invalid_input_is_flagged_never_a_silent_zero():
    for u_ref, G, b in (
        ([np.nan, 0.0], [[1.0, 0.0]], [1.0]),
        ([0.0, 0.0], [[np.inf, 0.0]], [1.0]),
        ([0.0, 0.0], [[1.0, 0.0]], [np.nan]),
    ):
        res = solve_exact(make_problem([u_ref], G, b))
        assert res.status[0] == FilterStatus.INVALID_INPUT
        assert np.all(np.isnan(res.u[0]))


def test_unknown_qpsolvers_solver_is_an_error():
    with pytest.raises(ValueError, match="not installed"):
        solve_qpsolvers(make_problem([[0.0, 0.0]], [[1.0, 0.0]], [1.0]), "no_such_solver")
