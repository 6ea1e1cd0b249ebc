"""The splitting protocol: eq. 11 values, invariants of eq. 9-10 with the fixes, hand-over floor."""

import numpy as np
import pytest

from splitcbf_env.config import load_scenario
from splitcbf_env.core import splitting
from splitcbf_env.core.splitting import (
    drop_residues,
    handover_floor,
    init_alpha,
    project_simplex,
    unsaturated,
    update_alpha,
)
from splitcbf_env.core.world import World, initial_state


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
    v = rng.normal(0, 1, (6, 3, 7))
    mask = rng.random((6, 3, 7)) < 0.6
    lower = np.where(mask, rng.uniform(0, 0.05, mask.shape), 0.0)
    out = project_simplex(v, mask, lower)
    has = mask.any(-1)
    np.testing.assert_allclose(out.sum(-1)[has], 1.0, atol=1e-12)
    assert np.all(out.sum(-1)[~has] == 0.0)
    assert np.all(out[~mask] == 0.0)
    assert np.all(out >= lower - 1e-15) and np.all(out <= 1.0 + 1e-15)
    # it is the closest such point: no feasible perturbation moves closer
    for _ in range(20):
        d = rng.normal(0, 1e-3, out.shape) * mask
        d -= np.where(
            mask, d.sum(-1, keepdims=True) / np.maximum(mask.sum(-1, keepdims=True), 1), 0.0
        )
        moved = out + d
        ok = np.all((moved >= lower) | ~mask, axis=-1) & has
        dist_out = np.sum((out - v) ** 2 * mask, -1)
        dist_moved = np.sum((moved - v) ** 2 * mask, -1)
        assert np.all(dist_moved[ok] >= dist_out[ok] - 1e-12)


def test_projection_keeps_points_already_on_the_simplex():
    a = np.array([[0.2, 0.3, 0.5]])
    np.testing.assert_allclose(project_simplex(a, np.ones_like(a, dtype=bool), np.zeros_like(a)), a)


@pytest.mark.parametrize("floor", [0.0, 0.05])
@pytest.mark.parametrize("seed", range(10))
def test_update_preserves_the_invariants(seed, floor):
    rng = np.random.default_rng(seed)
    shape = (4, 2, 6)
    active = rng.random(shape) < 0.7
    alpha = project_simplex(rng.random(shape), active, np.zeros(shape))
    for _ in range(200):
        h = rng.uniform(-1, 10, shape)
        active = active & (h >= 0)
        alpha = update_alpha(alpha, h, active, beta=0.5, dt=0.1, floor_share=floor)
        has = active.any(-1)
        np.testing.assert_allclose(alpha.sum(-1)[has], 1.0, atol=1e-9)
        assert np.all(alpha[~active] == 0.0)
        assert np.all((alpha >= 0) & (alpha <= 1))


def test_paper_update_conserves_the_sum_without_projection_when_unsaturated():
    alpha = np.array([[[0.2, 0.3, 0.5]]])
    h = np.array([[[1.0, 2.0, 3.0]]])
    out = update_alpha(
        alpha, h, np.ones_like(alpha, dtype=bool), beta=0.01, dt=0.05, floor_share=0.0
    )
    w = alpha * h
    expected = alpha + 0.05 * 0.01 * (3 * w - w.sum())
    np.testing.assert_allclose(out, expected, atol=1e-15)


def test_saturated_robot_does_not_make_the_sum_drift():
    # robot 0 holds everything: gamma is 0 for all, nothing changes (the paper's sum drift)
    alpha = np.array([[[1.0, 0.0, 0.0]]])
    out = update_alpha(
        alpha,
        np.array([[[1.0, 5.0, 5.0]]]),
        np.ones((1, 1, 3), dtype=bool),
        beta=1.0,
        dt=0.1,
        floor_share=0.0,
    )
    np.testing.assert_allclose(out, alpha)


def test_leaving_robot_hands_its_share_on():
    alpha = np.array([[[0.5, 0.3, 0.2]]])
    active = np.array([[[False, True, True]]])
    out = update_alpha(alpha, np.array([[[-0.1, 2.0, 2.0]]]), active, 0.05, 0.05, 0.0)
    assert out[0, 0, 0] == 0.0
    np.testing.assert_allclose(out.sum(), 1.0)
    assert out[0, 0, 1] > 0.3 and out[0, 0, 2] > 0.2


def test_handover_floor_goes_to_the_two_largest_h():
    h = np.array([[[1.0, 7.0, 3.0, 9.0]]])
    active = np.array([[[True, True, True, False]]])
    np.testing.assert_allclose(handover_floor(h, active, 0.05), [[[0, 0.05, 0.05, 0]]])
    out = update_alpha(np.array([[[1.0, 0.0, 0.0, 0.0]]]), h, active, 0.05, 0.05, 0.05)
    assert out[0, 0, 1] >= 0.05 - 1e-15 and out[0, 0, 2] >= 0.05 - 1e-15


def test_permuting_robots_permutes_coefficients():
    rng = np.random.default_rng(3)
    alpha = project_simplex(
        rng.random((1, 2, 5)), np.ones((1, 2, 5), dtype=bool), np.zeros((1, 2, 5))
    )
    h = rng.uniform(0, 5, (1, 2, 5))
    act = np.ones((1, 2, 5), dtype=bool)
    perm = rng.permutation(5)
    a = update_alpha(alpha, h, act, 0.3, 0.1, 0.05)
    b = update_alpha(alpha[..., perm], h[..., perm], act, 0.3, 0.1, 0.05)
    np.testing.assert_allclose(a[..., perm], b, atol=1e-15)


def test_handover_floor_ties_go_to_the_lower_index():
    h = np.array([[[3.0, 5.0, 5.0, 5.0, 1.0]]])
    active = np.array([[[True, True, True, True, True]]])
    lower = handover_floor(h, active, 0.05)
    np.testing.assert_array_equal(lower, [[[0.0, 0.05, 0.05, 0.0, 0.0]]])
    active[..., 1] = False
    np.testing.assert_array_equal(handover_floor(h, active, 0.05), [[[0.0, 0.0, 0.05, 0.05, 0.0]]])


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


def _two_paper_s1_steps(alpha):
    active = np.ones((1, 1, 5), dtype=bool)
    out = []
    for h in (PAPER_S1_H_5, PAPER_S1_H_6):
        alpha = update_alpha(alpha, np.array([[h]]), active, 0.05, 0.05, 0.05)
        out.append(alpha)
    return out


def test_the_projection_residue_is_dropped():
    alpha, _ = _two_paper_s1_steps(np.array([[PAPER_S1_ALPHA_4]]))
    assert alpha[0, 0, 0] == 0.0
    assert abs(alpha.sum() - 1.0) < 1e-15


def test_a_last_bit_change_no_longer_changes_the_saturated_robots(monkeypatch):
    """2.2e-16 more in one share: the same robots saturate and the shares stay that close."""
    start = np.array([[PAPER_S1_ALPHA_4]])
    nudged = start + np.array([[[0.0, 2.2e-16, 0.0, 0.0, 0.0]]])
    active = np.ones((1, 1, 5), dtype=bool)
    for a, b in zip(_two_paper_s1_steps(start), _two_paper_s1_steps(nudged), strict=True):
        np.testing.assert_array_equal(unsaturated(a, active), unsaturated(b, active))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
    monkeypatch.setattr(splitting, "SHARE_TOL", 0.0)  # without the tolerance the case parts
    a, b = _two_paper_s1_steps(start)[1], _two_paper_s1_steps(nudged)[1]
    assert np.abs(a - b).max() > 1e-3


@pytest.mark.parametrize("residue", [2.2e-17, 1e-12])
def test_drop_residues_zeroes_and_renormalises_only_rows_with_a_residue(residue):
    alpha = np.array([[[residue, 0.4, 0.6 - residue], [0.0, 0.25, 0.75]]])
    out = drop_residues(alpha)
    assert out[0, 0, 0] == 0.0 and out.sum(-1)[0, 0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(out[0, 1], alpha[0, 1])
