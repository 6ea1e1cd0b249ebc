"""The splitting protocol's kernel (``_split_global``): eq. 11 values, invariants of eq. 9-10
with the fixes, the hand-over floor, the projection and eq. 10's switch tolerance."""

import numpy as np
import pytest
from split_kernels import project, split_global

from splitcbf_env.config import load_scenario
from splitcbf_env.core.splitting import init_alpha
from splitcbf_env.core.world import World, initial_state
from splitcbf_env.fused import advance
from splitcbf_env.fused.advance import _top_two


def test_paper_s1_initial_coefficients_match_spec():
    world = World.from_scenario(load_scenario("paper_s1"))
    state = initial_state(world, world.x0[None])
    np.testing.assert_allclose(state.alpha[0, 0], [0.060, 0.274, 0.260, 0.210, 0.196], atol=5e-4)
    assert abs(state.alpha.sum() - 1.0) < 1e-12


def test_init_excludes_robots_outside_the_safe_set():
    alpha = init_alpha(np.array([[[2.0, -1.0, 6.0]]]))
    np.testing.assert_allclose(alpha, [[[0.25, 0.0, 0.75]]])
    assert np.all(init_alpha(np.array([[[-1.0, -2.0]]])) == 0.0)


@pytest.mark.parametrize("seed", range(20))
def test_projection_lands_on_the_simplex(seed):
    rng = np.random.default_rng(seed)
    for _ in range(6):
        v = rng.normal(0, 1, 7)
        mask = rng.random(7) < 0.6
        lower = np.where(mask, rng.uniform(0, 0.05, 7), 0.0)
        out = project(v, mask, lower)
        if not mask.any():
            assert np.all(out == 0.0)
            continue
        assert abs(out.sum() - 1.0) < 1e-12
        assert np.all(out[~mask] == 0.0)
        assert np.all(out >= lower - 1e-15) and np.all(out <= 1.0 + 1e-15)
        # it is the closest such point: no feasible perturbation moves closer
        for _ in range(20):
            d = rng.normal(0, 1e-3, 7) * mask
            d -= np.where(mask, d.sum() / mask.sum(), 0.0)
            moved = out + d
            if np.all((moved >= lower) | ~mask):
                assert np.sum((moved - v) ** 2 * mask) >= np.sum((out - v) ** 2 * mask) - 1e-12


def test_projection_keeps_points_already_on_the_simplex():
    a = np.array([0.2, 0.3, 0.5])
    np.testing.assert_allclose(project(a, np.ones(3, bool), np.zeros(3)), a, rtol=0, atol=1e-15)


def test_projection_by_hand():
    """(0.9, 0.6, -1) onto the simplex: theta = (1.5 - 1) / 2, so (0.65, 0.35, 0)."""
    out = project([0.9, 0.6, -1.0], np.ones(3, bool), np.zeros(3))
    np.testing.assert_allclose(out, [0.65, 0.35, 0.0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("floor", [0.0, 0.05])
@pytest.mark.parametrize("seed", range(10))
def test_update_preserves_the_invariants(seed, floor):
    rng = np.random.default_rng(seed)
    m, n = 2, 6
    active = rng.random((m, n)) < 0.7
    active[:, 0] = True
    alpha = np.where(active, rng.random((m, n)), 0.0)
    alpha /= alpha.sum(-1, keepdims=True)
    for _ in range(200):
        h = rng.uniform(-1, 10, (m, n))
        active &= h >= 0
        h = np.where(active, h, -1.0)  # once out of the safe set, out for good
        alpha = split_global(alpha, h, beta=0.5, dt=0.1, floor=floor)
        has = active.any(-1)
        np.testing.assert_allclose(alpha.sum(-1)[has], 1.0, atol=1e-9)
        assert np.all(alpha[~active] == 0.0)
        assert np.all((alpha >= 0) & (alpha <= 1))
        if floor:  # the two active robots of largest h hold at least the floor
            top = np.argsort(-np.where(active, h, -np.inf), axis=-1, kind="stable")[:, :2]
            for mm in range(m):
                held = [j for j in top[mm] if active[mm, j]]
                if len(held) == 2:
                    assert np.all(alpha[mm, held] >= floor - 1e-12)


def test_paper_update_conserves_the_sum_without_projection_when_unsaturated():
    alpha = np.array([[0.2, 0.3, 0.5]])
    h = np.array([[1.0, 2.0, 3.0]])
    out = split_global(alpha, h, beta=0.01, dt=0.05, floor=0.0)
    w = alpha * h
    expected = alpha + 0.05 * 0.01 * (3 * w - w.sum())
    np.testing.assert_allclose(out, expected, atol=1e-15)


def test_saturated_robot_does_not_make_the_sum_drift():
    # robot 0 holds everything: gamma is 0 for all, nothing changes (the paper's sum drift)
    alpha = np.array([[1.0, 0.0, 0.0]])
    out = split_global(alpha, [[1.0, 5.0, 5.0]], beta=1.0, dt=0.1, floor=0.0)
    np.testing.assert_array_equal(out, alpha)


def test_leaving_robot_hands_its_share_on():
    alpha = np.array([[0.5, 0.3, 0.2]])
    out = split_global(alpha, [[-0.1, 2.0, 2.0]], beta=0.05, dt=0.05, floor=0.0)
    assert out[0, 0] == 0.0
    np.testing.assert_allclose(out.sum(), 1.0)
    assert out[0, 1] > 0.3 and out[0, 2] > 0.2
    # a failed robot hands on as one outside the safe set does
    failed = split_global(
        alpha, [[5.0, 2.0, 2.0]], beta=0.05, dt=0.05, floor=0.0, failed=[True, False, False]
    )
    np.testing.assert_array_equal(failed, out)


def test_resolved_tasks_keep_no_share():
    alpha = np.array([[0.5, 0.5], [0.2, 0.8]])
    h = np.ones((2, 2))
    out = split_global(alpha, h, beta=0.05, dt=0.05, floor=0.0, satisfied=[True, False])
    assert np.all(out[0] == 0.0)
    np.testing.assert_allclose(out[1].sum(), 1.0, atol=1e-15)


def _floor(h, active, share):
    lower = np.empty(len(h))
    _top_two(np.asarray(h, float), np.asarray(active, bool), lower, share)
    return lower


def test_handover_floor_goes_to_the_two_largest_h():
    h = np.array([1.0, 7.0, 3.0, 9.0])
    active = np.array([True, True, True, False])
    np.testing.assert_allclose(_floor(h, active, 0.05), [0, 0.05, 0.05, 0])
    out = split_global(
        [[1.0, 0.0, 0.0, 0.0]], [[1.0, 7.0, 3.0, -9.0]], beta=0.05, dt=0.05, floor=0.05
    )
    assert out[0, 1] >= 0.05 - 1e-15 and out[0, 2] >= 0.05 - 1e-15
    assert out[0, 3] == 0.0 and abs(out.sum() - 1.0) < 1e-15
    assert np.all(_floor(h, active, 0.0) == 0.0)  # the paper protocol: no floor


def test_permuting_robots_permutes_coefficients():
    rng = np.random.default_rng(3)
    alpha = rng.random((2, 5))
    alpha /= alpha.sum(-1, keepdims=True)
    h = rng.uniform(0, 5, (2, 5))
    perm = rng.permutation(5)
    a = split_global(alpha, h, beta=0.3, dt=0.1, floor=0.05)
    b = split_global(alpha[:, perm], h[:, perm], beta=0.3, dt=0.1, floor=0.05)
    np.testing.assert_allclose(a[:, perm], b, atol=1e-15)


def test_handover_floor_ties_go_to_the_lower_index():
    h = np.array([3.0, 5.0, 5.0, 5.0, 1.0])
    active = np.ones(5, bool)
    np.testing.assert_array_equal(_floor(h, active, 0.05), [0.0, 0.05, 0.05, 0.0, 0.0])
    active[1] = False
    np.testing.assert_array_equal(_floor(h, active, 0.05), [0.0, 0.0, 0.05, 0.05, 0.0])


# paper_s1 at steps 4-6: robot 0 holds no share; the projection at step 5 leaves it a 2.2e-17
# rounding residue (docs/model.md §3)
PAPER_S1_ALPHA_4 = [
    0.0,
    0.3285836774216581,
    0.2980279547757588,
    0.1986854405502721,
    0.17470292725231087,
]
PAPER_S1_H_5 = [
    1.9726853378602733,
    9.946637783075651,
    9.417601067315365,
    7.54309419617412,
    7.048660801566874,
]
PAPER_S1_H_6 = [
    1.9226853378602726,
    9.896863952319613,
    9.367803788781323,
    7.493221969261318,
    6.998770804436417,
]


def _two_paper_s1_steps(alpha, py=False):
    out = []
    for h in (PAPER_S1_H_5, PAPER_S1_H_6):
        alpha = split_global(alpha, [h], beta=0.05, dt=0.05, floor=0.05, py=py)
        out.append(alpha)
    return out


def test_the_projection_residue_is_dropped():
    alpha, _ = _two_paper_s1_steps(np.array([PAPER_S1_ALPHA_4]))
    assert alpha[0, 0] == 0.0
    assert abs(alpha.sum() - 1.0) < 1e-15


def test_a_last_bit_change_no_longer_changes_the_saturated_robots(monkeypatch):
    """2.2e-16 more in one share: the same robots saturate and the shares stay that close."""
    start = np.array([PAPER_S1_ALPHA_4])
    nudged = start + np.array([[0.0, 2.2e-16, 0.0, 0.0, 0.0]])
    for a, b in zip(_two_paper_s1_steps(start), _two_paper_s1_steps(nudged), strict=True):
        np.testing.assert_array_equal(a > 0.0, b > 0.0)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    # the kernel as plain Python reads the module's tolerance: without it the case parts
    monkeypatch.setattr(advance, "SHARE_TOL", 0.0)
    a, b = _two_paper_s1_steps(start, py=True)[1], _two_paper_s1_steps(nudged, py=True)[1]
    assert np.abs(a - b).max() > 1e-3


@pytest.mark.parametrize("residue", [2.2e-17, 1e-12])
def test_residues_are_zeroed_and_only_their_row_renormalised(residue):
    """A share left at ``residue`` by the step is dropped; a row without one is untouched."""
    alpha = np.array([[residue, 0.4, 0.6 - residue], [0.0, 0.25, 0.75]])
    out = split_global(alpha, np.ones((2, 3)), beta=0.0, dt=0.05, floor=0.0)
    assert out[0, 0] == 0.0 and out[0].sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(out[1], alpha[1])
