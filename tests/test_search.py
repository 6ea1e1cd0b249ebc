"""Coverage memory and random target layouts (docs/model.md §9.5), and the frontier baseline."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import splitcbf_env
from splitcbf_env import BatchedEnv, load_scenario
from splitcbf_env.agents import make_policy
from splitcbf_env.cli import main
from splitcbf_env.config import Communication
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.search import cell_centers, map_bounds

MEMORY = ObservationConfig(coverage_memory=3)


def _disc_cells(world, x):
    """Cells whose centre lies within the sensing range of each point of ``x`` ``(N, 2)``."""
    cells = cell_centers(world)
    d2 = np.sum((cells[None] - x[:, None]) ** 2, axis=-1)
    return d2 <= world.scenario.sensing.range**2


def test_memory_appends_its_slots_and_leaves_the_rest_unchanged():
    plain = BatchedEnv("search", 2, randomize=30.0)
    memo = BatchedEnv("search", 2, randomize=30.0, observation=MEMORY)
    assert memo.layout.slices["uncovered"] == slice(plain.obs_dim, plain.obs_dim + 9)
    a, b = plain.reset(seed=4), memo.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        np.testing.assert_array_equal(b.obs[..., : plain.obs_dim], a.obs)
        np.testing.assert_array_equal(b.reward, a.reward)
        act = rng.uniform(-1, 1, (2, 4, 2))
        a, b = plain.step(act), memo.step(act)
    assert np.all(memo.layout.field(b.obs, "uncovered", "present") == 1.0)


def test_team_grid_marks_the_cells_under_every_sensing_disc():
    env = BatchedEnv("search", 1, action_mode="velocity", observation=MEMORY)
    tr = env.reset(seed=0)
    team = np.any(_disc_cells(env.world, tr.state.x[0]), axis=0)
    assert 0 < team.sum() < team.size
    np.testing.assert_array_equal(tr.state.covered[0], np.broadcast_to(team, (4, team.size)))
    for _ in range(10):
        tr = env.step(np.tile([0.0, 1.0], (1, 4, 1)))
        team |= np.any(_disc_cells(env.world, tr.state.x[0]), axis=0)
    np.testing.assert_array_equal(tr.state.covered[0, 2], team)
    # the slots: the nearest unmarked centres relative to the robot, over L
    cells, x = cell_centers(env.world), tr.state.x[0, 0]
    free = cells[~team]
    near = free[np.argsort(np.linalg.norm(free - x, axis=-1), kind="stable")[:3]]
    got = env.layout.group(tr.obs, "uncovered")[0, 0]
    scale = env._fused.consts.frame_scale
    np.testing.assert_allclose(got[:, :2], (near - x) / scale, atol=1e-6)


@pytest.mark.parametrize(("reach", "hears"), [(50.0, [[0], [1]]), (150.0, [[0, 1], [0, 1, 2]])])
def test_grids_merge_only_over_links(reach, hears):
    """Starts 100 apart: range 50 links nobody, range 150 each robot to its neighbours."""
    sc = replace(load_scenario("search"), communication=Communication(range=reach))
    env = BatchedEnv(sc, 1, observation=MEMORY)
    tr = env.reset(seed=0)
    own = _disc_cells(env.world, tr.state.x[0])
    for i, group in enumerate(hears):
        np.testing.assert_array_equal(tr.state.covered[0, i], np.any(own[group], axis=0))


def test_random_layouts_are_seeded_free_and_differ_between_resets():
    env = BatchedEnv("search", 3, randomize_targets=True)
    world = env.world
    first = np.array(env.reset(seed=9).state.targets)
    again = np.array(BatchedEnv("search", 3, randomize_targets=True).reset(seed=9).state.targets)
    np.testing.assert_array_equal(first, again)
    later = np.array(env.reset().state.targets)
    assert not np.any(np.all(first == later, axis=-1))
    assert not np.any(np.all(first[0] == first[1], axis=-1))
    lo, hi = map_bounds(world)
    for layout in (first, later):
        assert np.all((layout >= lo) & (layout <= hi))
        for centre, radius in (
            (world.obstacle_center, world.obstacle_radius),
            (world.task_center, world.task_radius),
        ):
            gap = np.linalg.norm(layout[:, :, None] - centre[None, None], axis=-1) - radius
            assert np.all(gap > 0.0)
    # the fixed layout stays the scenario's, and the random one leaves the starts as they were
    fixed = BatchedEnv("search", 3, randomize=30.0).reset(seed=9).state
    np.testing.assert_array_equal(fixed.targets, np.broadcast_to(world.targets, first.shape))
    moved = BatchedEnv("search", 3, randomize=30.0, randomize_targets=True).reset(seed=9).state
    np.testing.assert_array_equal(moved.x, fixed.x)


def test_detection_uses_each_copys_targets():
    env = BatchedEnv("search", 2, action_mode="velocity", randomize_targets=True)
    steps = splitcbf_env.agents.rollout(env, make_policy("oracle", env), seed=3)
    final = steps[-1].state
    assert final.detected.sum() > 4
    r = env.scenario.sensing.detection_radius
    for e in range(2):
        xs = np.stack([tr.state.x[e] for tr in steps])  # (K, N, 2)
        near = np.linalg.norm(xs[:, :, None] - final.targets[e][None, None], axis=-1) <= r
        np.testing.assert_array_equal(np.any(near, axis=(0, 1)), final.detected[e])


def test_bad_search_options_are_refused():
    with pytest.raises(TypeError, match="randomize_targets must be a bool"):
        BatchedEnv("search", randomize_targets=1)
    with pytest.raises(ValueError, match="coverage_memory"):
        ObservationConfig(coverage_memory=-1)


def test_frontier_heads_for_distinct_uncovered_cells():
    env = BatchedEnv("search", 1, action_mode="velocity")
    tr = env.reset(seed=0)
    act = make_policy("frontier", env)(tr.obs, tr.info)[0]
    np.testing.assert_allclose(np.linalg.norm(act, axis=-1), 1.0)
    cells, x = cell_centers(env.world), tr.state.x[0]
    for i in range(4):
        rel = cells[~tr.state.covered[0, i]] - x[i]
        unit = rel / np.linalg.norm(rel, axis=-1, keepdims=True)
        assert np.max(unit @ act[i]) > 1.0 - 1e-9  # towards one uncovered centre


def test_pettingzoo_checks_with_the_search_options():
    """The SB3 and TorchRL checks: tests/test_vec_env.py and tests/test_torchrl.py."""
    env = splitcbf_env.parallel_env(
        "search", observation=MEMORY, randomize_targets=True, max_cycles=60
    )
    parallel_api_test(env, num_cycles=60)


def test_evaluate_takes_the_search_options(tmp_path, capsys):
    out = tmp_path / "ev"
    argv = ["evaluate", "--scenario", "search", "--policy", "frontier", "--episodes", "1"]
    argv += ["--randomize-targets", "--coverage-memory", "2", "--quiet", "--out", str(out)]
    assert main(argv) == 0
    res = json.loads((out / "evaluation.json").read_text())
    assert res["randomize_targets"] is True and res["coverage_memory"] == 2
    assert main(["evaluate", "--coverage-memory", "-1"]) == 2
    assert "--coverage-memory" in capsys.readouterr().err


def test_frames_draw_each_copys_random_layout():
    """render() draws the targets where this reset put them, not the scenario's."""
    env = splitcbf_env.parallel_env("search", render_mode="rgb_array", randomize_targets=True)
    env.reset(seed=4)
    env.render()
    renderer = env._renderer
    drawn = np.asarray(renderer.targets.get_offsets())
    np.testing.assert_array_equal(drawn, env.core.state.targets[0])
    assert not np.array_equal(drawn, env.core.world.targets)
    env.close()


def _fresh_cells(world, state, new):
    """Team and per-robot counts of cells newly covered from ``state`` to ``new`` (copy 0)."""
    old, disc = state.covered[0], _disc_cells(world, new.x[0])
    return int(np.sum(np.any(disc, axis=0) & ~np.any(old, axis=0))), np.sum(disc & ~old, axis=1)


@pytest.mark.parametrize("team", [True, False])
@pytest.mark.parametrize(("reach", "heading"), [(None, [0.0, 1.0]), (50.0, [1.0, 0.0])])
def test_coverage_reward_pays_the_newly_covered_cells(team, reach, heading):
    """Robot 0 moves, the others stand still. One team grid: robot 0 heads into new ground.
    Linked to nobody (range 50, starts 100 apart): it heads into the cells robot 1's disc covered
    at the reset, new to its own grid (per robot: paid), not to the team's (team: nothing)."""
    w = 0.25
    sc = load_scenario("search")
    if reach is not None:
        sc = replace(sc, communication=Communication(range=reach))
    base = BatchedEnv(sc, 1, action_mode="velocity", reward=RewardConfig(team=team))
    paid = BatchedEnv(sc, 1, action_mode="velocity", reward=RewardConfig(team=team, coverage=w))
    a, b = base.reset(seed=0), paid.reset(seed=0)
    act = np.zeros((1, 4, 2))
    act[0, 0] = heading
    totals = np.zeros(2, np.int64)  # the team's new cells, robot 0's own
    for _ in range(40):
        state = b.state
        a, b = base.step(act), paid.step(act)
        np.testing.assert_array_equal(b.state.x, a.state.x)
        shared, own = _fresh_cells(paid.world, state, b.state)
        expect = np.full(4, shared) if team else own
        np.testing.assert_allclose(b.reward[0] - a.reward[0], w * expect, atol=1e-12)
        if not team:
            assert np.all(own[1:] == 0)  # standing still earns nothing, from the first step
        totals += shared, own[0]
    if reach is None:
        assert totals[0] == totals[1] > 0
    else:
        assert totals[0] == 0 < totals[1]


def test_coverage_reward_is_off_by_default_and_validated():
    assert RewardConfig().coverage == 0.0
    for bad in (-0.1, math.inf, math.nan, True, "1"):
        with pytest.raises(ValueError, match=r"RewardConfig\.coverage"):
            RewardConfig(coverage=bad)
