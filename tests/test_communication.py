"""Limited communication (docs/model.md §9.2): symmetric seeded links and the local update."""

import pickle
from dataclasses import replace

import numpy as np
import pytest

from splitcbf_env import families
from splitcbf_env.config import Communication, load_scenario
from splitcbf_env.core.communication import link_uniforms, links
from splitcbf_env.core.splitting import (
    handover_floor,
    local_floor,
    project_simplex,
    update_alpha,
    update_alpha_local,
)
from splitcbf_env.core.world import World, initial_state, serving
from splitcbf_env.engine import step
from splitcbf_env.simulate import baseline_reference, simulate


def random_links(rng, batch, n, p):
    up = np.triu(rng.random((batch, n, n)) < p, 1)
    return up | np.swapaxes(up, 1, 2)


def test_links_are_symmetric_seeded_and_drop_at_the_rate():
    x = np.random.default_rng(0).uniform(0, 300, (4, 6, 2))
    comm = Communication(range=150.0, dropout=0.3)
    seed, k = np.array([0, 0, 1, 2]), np.array([5, 5, 5, 5])
    a = links(x, comm, seed, k)
    assert np.array_equal(a, np.swapaxes(a, 1, 2)) and not a[:, range(6), range(6)].any()
    np.testing.assert_array_equal(a, links(x, comm, seed, k))
    d = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1)
    assert not np.any(a & (d > 150.0))
    u = link_uniforms(np.arange(50), np.arange(50) * 7, 40)
    assert np.array_equal(u, np.swapaxes(u, 1, 2))
    assert np.all((u >= 0.0) & (u < 1.0))
    upper_i, upper_j = np.triu_indices(40, 1)
    pairs = u[:, upper_i, upper_j]
    assert abs(np.mean(pairs < 0.3) - 0.3) < 0.01  # 39,000 draws
    assert abs(np.corrcoef(pairs[:-1].ravel(), pairs[1:].ravel())[0, 1]) < 0.02
    assert not np.array_equal(link_uniforms(np.array([0]), np.array([1]), 5), u[:1, :5, :5])
    everyone = links(x, Communication(), seed, k)
    assert np.array_equal(everyone, np.broadcast_to(~np.eye(6, dtype=bool), (4, 6, 6)))


def test_exchange_is_eq_10_over_the_neighbours():
    """Unsaturated, no floor, all links up: the local step is the global one (no projection)."""
    rng = np.random.default_rng(1)
    alpha = rng.uniform(0.5, 1, (3, 2, 5))
    alpha /= alpha.sum(-1, keepdims=True)
    h = rng.uniform(1, 5, (3, 2, 5))
    serve = np.ones_like(alpha, dtype=bool)
    full = np.broadcast_to(~np.eye(5, dtype=bool), (3, 5, 5))
    local, held = update_alpha_local(alpha, 0 * alpha, h, serve, full, 0.05, 0.05, 0.0)
    np.testing.assert_allclose(local, update_alpha(alpha, h, serve, 0.05, 0.05, 0.0), atol=1e-15)
    assert np.all(held == 0.0)
    # over a path graph 0-1-2-3-4 robot i sums only over its neighbours
    path = np.zeros((3, 5, 5), dtype=bool)
    path[:, range(4), range(1, 5)] = path[:, range(1, 5), range(4)] = True
    local, _ = update_alpha_local(alpha, 0 * alpha, h, serve, path, 0.05, 0.05, 0.0)
    w = alpha * h
    expected = alpha + 0.05 * 0.05 * np.sum(path[:, None] * (w[..., :, None] - w[..., None, :]), -1)
    np.testing.assert_allclose(local, expected, atol=1e-15)


def test_local_floor_is_the_global_floor_on_a_complete_graph():
    rng = np.random.default_rng(2)
    h = rng.uniform(-1, 9, (20, 3, 6))
    serve = h >= 0
    full = np.broadcast_to(~np.eye(6, dtype=bool), (20, 6, 6))
    np.testing.assert_array_equal(local_floor(h, serve, full, 0.05), handover_floor(h, serve, 0.05))
    alone = np.zeros((20, 6, 6), dtype=bool)
    np.testing.assert_array_equal(local_floor(h, serve, alone, 0.05), np.where(serve, 0.05, 0.0))


@pytest.mark.parametrize("floor", [0.0, 0.05])
@pytest.mark.parametrize("seed", range(8))
def test_local_update_conserves_the_total_share_exactly(seed, floor):
    """Random graphs, robots leaving for good: alpha + held sums to 1, held only where isolated."""
    rng = np.random.default_rng(seed)
    shape = (4, 2, 7)
    serve = np.ones(shape, dtype=bool)
    alpha = project_simplex(rng.random(shape), serve, np.zeros(shape))
    held = np.zeros(shape)
    for _ in range(300):
        serve &= rng.random(shape) > 0.01  # leaving (h < 0 or failure) is permanent
        h = np.where(serve, rng.uniform(0, 10, shape), -1.0)
        link = random_links(rng, 4, 7, float(rng.uniform(0, 0.6)))
        alpha, held = update_alpha_local(alpha, held, h, serve, link, 0.5, 0.1, floor)
        np.testing.assert_allclose((alpha + held).sum(-1), 1.0, atol=1e-12)
        assert np.all((alpha >= 0.0) & (alpha <= 1.0)) and np.all(held >= 0.0)
        assert np.all(alpha[~serve] == 0.0) and np.all(held[serve] == 0.0)
        hears_server = np.any(link[:, None] & serve[..., None, :], axis=-1)
        assert np.all(held[hears_server] == 0.0)
    assert np.any(held > 0.0)  # the sweep did strand shares


def test_stranded_share_is_handed_on_once_a_server_is_in_range():
    alpha = np.array([[[0.7, 0.3, 0.0]]])
    serve = np.array([[[False, True, True]]])
    h = np.array([[[-1.0, 2.0, 3.0]]])
    none = np.zeros((1, 3, 3), dtype=bool)
    a1, held = update_alpha_local(alpha, 0 * alpha, h, serve, none, 0.05, 0.05, 0.0)
    np.testing.assert_allclose(a1, [[[0.0, 0.3, 0.0]]])
    np.testing.assert_allclose(held, [[[0.7, 0.0, 0.0]]])
    link = none.copy()
    link[0, 0, 1:] = link[0, 1:, 0] = True
    a2, held = update_alpha_local(a1, held, h, serve, link, 0.05, 0.05, 0.0)
    np.testing.assert_allclose(a2, [[[0.0, 0.65, 0.35]]])  # equal parts to the servers it hears
    assert np.all(held == 0.0)


def test_floor_is_pulled_from_neighbours_with_a_surplus():
    alpha = np.array([[[0.9, 0.1, 0.0, 0.0]]])
    h = np.array([[[5.0, 1.0, 4.0, 0.5]]])
    serve = np.ones_like(alpha, dtype=bool)
    link = np.zeros((1, 4, 4), dtype=bool)
    link[0, 0, 2] = link[0, 2, 0] = True  # robot 2 hears robot 0 only
    out, _ = update_alpha_local(alpha, 0 * alpha, h, serve, link, 0.0, 0.05, 0.05)
    np.testing.assert_allclose(out, [[[0.85, 0.1, 0.05, 0.0]]], atol=1e-15)
    # robot 3 hears nobody: top two of {3}, but no donor, so it stays at 0; robot 1 likewise


def test_without_the_table_nothing_changes():
    s = load_scenario("paper_s2")
    base, _ = simulate(s)
    same, _ = simulate(replace(s, communication=None), seed=5)
    for key, value in base.arrays().items():
        np.testing.assert_array_equal(value, same.arrays()[key])


def run_local(scenario, seed):
    """Step the baseline, checking the documented invariants at every step; return the drift."""
    world = World.from_scenario(scenario)
    state = initial_state(world, world.x0[None], link_seed=seed)
    worst = 0.0
    for _ in range(scenario.steps):
        state, _ = step(world, state, baseline_reference(world, state))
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
    state = initial_state(world, world.x0[None], link_seed=4)
    for _ in range(60):
        state, _ = step(world, state, baseline_reference(world, state))
    copy = pickle.loads(pickle.dumps(state))
    for _ in range(40):
        state, _ = step(world, state, baseline_reference(world, state))
        copy, _ = step(world, copy, baseline_reference(world, copy))
    np.testing.assert_array_equal(state.alpha, copy.alpha)
    np.testing.assert_array_equal(state.alpha, a.alpha[100][None])
