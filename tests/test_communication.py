"""Limited communication (docs/model.md §9.2): the kernels' symmetric seeded links (``_links``)
and the local splitting update (``_split_local``), alone and in the compiled step."""

import pickle
from dataclasses import replace

import numpy as np
import pytest
from split_kernels import link_matrix, split_global, split_local

from splitcbf_env import families
from splitcbf_env.config import Communication, load_scenario
from splitcbf_env.core.nominal import coverage_velocity
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.world import World, initial_state, serving
from splitcbf_env.fused.step import FusedStep
from splitcbf_env.simulate import simulate

FULL = np.inf  # no range: every pair is a candidate link


def _line(*xs):
    """Robots at ``(x, 0)``."""
    return np.array([[x, 0.0] for x in xs])


def test_links_are_symmetric_seeded_and_within_range():
    rng = np.random.default_rng(0)
    x = rng.uniform(0, 300, (6, 2))
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)
    for seed, k in ((0, 5), (1, 5), (2, 5), (0, 6)):
        a = link_matrix(x, comm_range=150.0, dropout=0.3, seed=seed, k=k)
        assert np.array_equal(a, a.T) and not a.diagonal().any()
        np.testing.assert_array_equal(
            a, link_matrix(x, comm_range=150.0, dropout=0.3, seed=seed, k=k)
        )
        assert not np.any(a & (d > 150.0))
    everyone = link_matrix(x)
    assert np.array_equal(everyone, ~np.eye(6, dtype=bool))
    np.testing.assert_array_equal(
        link_matrix(x, comm_range=150.0), (d <= 150.0) & ~np.eye(6, dtype=bool)
    )


def test_links_drop_at_the_rate_independently_across_steps_and_seeds():
    x = np.zeros((40, 2))
    upper = np.triu_indices(40, 1)
    up = np.array([link_matrix(x, dropout=0.3, seed=7, k=k)[upper] for k in range(50)])
    assert abs(np.mean(~up) - 0.3) < 0.01  # 39,000 draws
    assert abs(np.corrcoef(up[:-1].ravel(), up[1:].ravel())[0, 1]) < 0.02
    other = np.array([link_matrix(x, dropout=0.3, seed=8, k=k)[upper] for k in range(50)])
    assert abs(np.corrcoef(up.ravel(), other.ravel())[0, 1]) < 0.02


def test_exchange_is_eq_10_over_the_neighbours():
    """Unsaturated, no floor, all links up: the local step is the global one (no projection)."""
    rng = np.random.default_rng(1)
    x = _line(0.0, 10.0, 20.0, 30.0, 40.0)
    for _ in range(3):
        alpha = rng.uniform(0.5, 1, (2, 5))
        alpha /= alpha.sum(-1, keepdims=True)
        h = rng.uniform(1, 5, (2, 5))
        kw = {"beta": 0.05, "dt": 0.05, "floor": 0.0}
        local, held = split_local(alpha, 0 * alpha, h, x, comm_range=FULL, **kw)
        np.testing.assert_allclose(local, split_global(alpha, h, **kw), atol=1e-15)
        assert np.all(held == 0.0)
        # over the path graph 0-1-2-3-4 (range 15) robot i sums only over its neighbours
        local, _ = split_local(alpha, 0 * alpha, h, x, comm_range=15.0, **kw)
        path = np.abs(np.subtract.outer(range(5), range(5))) == 1
        w = alpha * h
        expected = alpha + 0.05 * 0.05 * np.sum(path * (w[:, :, None] - w[:, None, :]), -1)
        np.testing.assert_allclose(local, expected, atol=1e-15)


def test_the_floor_goes_to_the_two_largest_h_on_a_complete_graph_and_nowhere_alone():
    """No exchange (beta = 0): on a complete graph the two serving robots of largest h are lifted
    to the floor, as the global protocol's floor; robots that hear nobody keep their shares."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        h = rng.uniform(-1, 9, (3, 6))
        serve = h >= 0
        alpha = np.where(serve, rng.random((3, 6)) ** 4, 0.0)
        alpha /= np.maximum(alpha.sum(-1, keepdims=True), 1e-300)
        kw = {"beta": 0.0, "dt": 0.05, "floor": 0.05}
        out, _ = split_local(alpha, 0 * alpha, h, np.zeros((6, 2)), comm_range=FULL, **kw)
        for mm in range(3):
            if serve[mm].sum() < 2 or not alpha[mm].any():
                continue
            top = np.argsort(-np.where(serve[mm], h[mm], -np.inf), kind="stable")[:2]
            assert np.all(out[mm, top] >= 0.05 - 1e-12), (alpha[mm], out[mm])
            np.testing.assert_allclose(out[mm].sum(), 1.0, atol=1e-12)
            assert np.all(out[mm][~serve[mm]] == 0.0)
        far = np.arange(6)[:, None] * [1000.0, 0.0]
        alone, _ = split_local(alpha, 0 * alpha, h, far, comm_range=15.0, **kw)
        np.testing.assert_array_equal(alone, np.where(serve, alpha, 0.0))


@pytest.mark.parametrize("floor", [0.0, 0.05])
@pytest.mark.parametrize("seed", range(8))
def test_local_update_conserves_the_total_share_exactly(seed, floor):
    """Random geometric graphs, robots leaving for good: alpha + held sums to 1, held only where
    isolated."""
    rng = np.random.default_rng(seed)
    m, n = 2, 7
    serve = np.ones((m, n), dtype=bool)
    alpha = rng.random((m, n))
    alpha /= alpha.sum(-1, keepdims=True)
    held = np.zeros((m, n))
    stranded = False
    for k in range(300):
        serve &= rng.random((m, n)) > 0.01  # leaving (h < 0 or failure) is permanent
        h = np.where(serve, rng.uniform(0, 10, (m, n)), -1.0)
        x = rng.uniform(0, 100, (n, 2))
        reach = float(rng.uniform(0, 60))
        alpha, held = split_local(
            alpha,
            held,
            h,
            x,
            comm_range=reach,
            dropout=0.2,
            seed=seed,
            k=k,
            beta=0.5,
            dt=0.1,
            floor=floor,
        )
        np.testing.assert_allclose((alpha + held).sum(-1), 1.0, atol=1e-12)
        assert np.all((alpha >= 0.0) & (alpha <= 1.0)) and np.all(held >= 0.0)
        assert np.all(alpha[~serve] == 0.0) and np.all(held[serve] == 0.0)
        link = link_matrix(x, comm_range=reach, dropout=0.2, seed=seed, k=k)
        hears_server = np.any(link[None] & serve[:, None, :], axis=-1)
        assert np.all(held[hears_server] == 0.0)
        stranded |= bool(np.any(held > 0.0))
    assert stranded  # the sweep did strand shares


def test_a_resolved_task_keeps_no_share_nor_held():
    alpha, held = np.array([[0.5, 0.5]]), np.array([[0.0, 0.0]])
    out, held = split_local(
        alpha,
        held,
        [[1.0, -1.0]],
        _line(0.0, 100.0),
        comm_range=15.0,
        beta=0.05,
        dt=0.05,
        floor=0.0,
        missed=[True],
    )
    assert np.all(out == 0.0) and np.all(held == 0.0)


def test_stranded_share_is_handed_on_once_a_server_is_in_range():
    alpha = np.array([[0.7, 0.3, 0.0]])
    h = np.array([[-1.0, 2.0, 3.0]])
    kw = {"comm_range": 15.0, "beta": 0.05, "dt": 0.05, "floor": 0.0}
    a1, held = split_local(alpha, 0 * alpha, h, _line(0.0, 100.0, 200.0), **kw)
    np.testing.assert_allclose(a1, [[0.0, 0.3, 0.0]])
    np.testing.assert_allclose(held, [[0.7, 0.0, 0.0]])
    a2, held = split_local(a1, held, h, _line(0.0, 10.0, -10.0), **kw)  # 0 hears 1 and 2
    np.testing.assert_allclose(a2, [[0.0, 0.65, 0.35]])  # equal parts to the servers it hears
    assert np.all(held == 0.0)


def test_floor_is_pulled_from_neighbours_with_a_surplus():
    alpha = np.array([[0.9, 0.1, 0.0, 0.0]])
    h = np.array([[5.0, 1.0, 4.0, 0.5]])
    x = _line(0.0, 100.0, 10.0, 200.0)  # robot 2 hears robot 0 only
    out, _ = split_local(alpha, 0 * alpha, h, x, comm_range=15.0, beta=0.0, dt=0.05, floor=0.05)
    np.testing.assert_allclose(out, [[0.85, 0.1, 0.05, 0.0]], atol=1e-15)
    # robot 3 hears nobody: top two of {3}, but no donor, so it stays at 0; robot 1 likewise


def test_without_the_table_nothing_changes():
    s = load_scenario("paper_s2")
    base, _ = simulate(s)
    same, _ = simulate(replace(s, communication=None), seed=5)
    for key, value in base.arrays().items():
        np.testing.assert_array_equal(value, same.arrays()[key])


def _baseline(world):
    """The compiled step of the CBF baseline (coverage action mode) and its first action."""
    fused = FusedStep(
        world, velocity_mode=False, observation=ObservationConfig(), reward=RewardConfig()
    )
    v_max = world.v_max[None, :, None]
    return lambda state, out: fused(state, coverage_velocity(world, out.coverage_grad) / v_max)


def run_local(scenario, seed):
    """Step the baseline, checking the documented invariants at every step; return the drift."""
    world = World.from_scenario(scenario)
    state = initial_state(world, world.x0[None], link_seed=seed)
    step = _baseline(world)
    state, out = step(state, _Zero)
    worst = 0.0
    for _ in range(scenario.steps - 1):
        state, out = step(state, out)
        pending = state.pending[0]
        total = (state.alpha + state.held)[0].sum(-1)
        np.testing.assert_allclose(total[pending], 1.0, atol=1e-12)
        serve = serving(state, state.h)[0]
        assert np.all(state.alpha[0][~serve] == 0.0)
        can = pending & serve.any(-1)
        drift = 1.0 - state.alpha[0].sum(-1)
        np.testing.assert_allclose(drift[can], state.held[0].sum(-1)[can], atol=1e-12)
        worst = max(worst, float(np.max(drift[can], initial=0.0)))
    return worst, state


class _Zero:
    """A step output whose coverage gradient is 0 (the first step stands still)."""

    coverage_grad = 0.0


@pytest.mark.parametrize("seed", [0, 2, 3])
def test_local_update_in_the_world_keeps_the_documented_invariants(seed):
    s = replace(families.failure(seed), communication=Communication(range=100.0, dropout=0.1))
    worst, state = run_local(s, seed)
    # docs/failures.md: the worst drift measured on the failure family at finite ranges is 0.69
    # (the failed robot's share, stranded until a serving robot comes within range)
    assert 0.3 < worst <= 0.70
    assert state.satisfied.all()


def test_dropout_runs_are_seeded_and_pickle_mid_episode():
    s = replace(load_scenario("failure"), communication=Communication(range=150.0, dropout=0.3))
    a, _ = simulate(s, seed=4)
    b, _ = simulate(s, seed=4)
    c, _ = simulate(s, seed=5)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    assert not np.array_equal(a.alpha, c.alpha)
    world = World.from_scenario(s)
    step = _baseline(world)
    state, out = step(initial_state(world, world.x0[None], link_seed=4), _Zero)
    for _ in range(60):
        state, out = step(state, out)
    copy, copy_out = pickle.loads(pickle.dumps((state, out)))
    for _ in range(40):
        state, out = step(state, out)
        copy, copy_out = step(copy, copy_out)
    np.testing.assert_array_equal(state.alpha, copy.alpha)
    np.testing.assert_array_equal(state.held, copy.held)
