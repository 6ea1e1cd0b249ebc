"""The grid's near pairs, and the grid path of the pairwise work equal to the dense path.

The dense formulas are the reference: robot-robot rows, contacts and clearances, and the
teammate slots must come out the same (bit for bit) through the grid, on the built-ins, the
seeded families and random large swarms with failures, limited communication, moving obstacles
and unicycles.
"""

import math

import numpy as np
import pytest

import splitcbf_env.core.neighbours as nb
from splitcbf_env import families
from splitcbf_env.config import (
    Communication,
    Failure,
    Obstacle,
    Robot,
    Scenario,
    Sensing,
    Target,
    Task,
)
from splitcbf_env.core.neighbours import near_pairs
from splitcbf_env.core.world import World, initial_state
from splitcbf_env.envs.batched import BatchedEnv

BUILT_INS = (
    "paper_s1",
    "paper_s2",
    "crossing",
    "multi_task",
    "search",
    "failure",
    "paper_s1_unicycle",
)


def _brute(x, cutoff):
    d = np.sqrt(np.sum((x[:, :, None] - x[:, None]) ** 2, axis=-1))
    return np.nonzero((d <= cutoff) & ~np.eye(x.shape[1], dtype=bool))


@pytest.mark.parametrize(
    ("batch", "n", "side", "cutoff"),
    [(1, 300, 1000.0, 65.0), (3, 120, 200.0, 30.0), (2, 1, 10.0, 5.0), (1, 70, 50.0, 1e6)],
)
def test_near_pairs_equal_brute_force(batch, n, side, cutoff):
    x = np.random.default_rng(n).uniform(-side, side, (batch, n, 2))
    got = near_pairs(x, cutoff)
    want = _brute(x, cutoff)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def test_near_pairs_keep_exact_ties_and_duplicates():
    """A lattice at exactly the cutoff spacing, and robots on top of each other."""
    grid = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(1, -1, 2) * 30.0
    x = np.concatenate([grid, grid[:, :5]], axis=1)  # five duplicates
    env, i, j = near_pairs(x, 30.0)
    want = _brute(x, 30.0)
    assert env.size == want[0].size and np.array_equal(i, want[1]) and np.array_equal(j, want[2])
    assert np.any((i == 0) & (j == 64))  # a duplicate pair at distance 0


def _ring(n, seed, **extra):
    """N robots near a ring (some clustered, some isolated), one task, an obstacle, targets."""
    rng = np.random.default_rng(seed)
    ring = n * 16.0 / (2.0 * math.pi)
    spots: list[np.ndarray] = []
    while len(spots) < n:  # apart from each other and from the obstacle's start
        a, r = 2.0 * math.pi * rng.uniform(), ring * rng.uniform(0.8, 2.0)
        spot = np.array([r * math.cos(a), r * math.sin(a)])
        far = all(np.linalg.norm(spot - q) > 30.0 for q in spots)
        if far and np.linalg.norm(spot - (0.5 * ring, 0.0)) > 40.0:
            spots.append(spot)
    uni = extra.pop("unicycles", False)
    robots = tuple(
        Robot(
            (float(spot[0]), float(spot[1])),
            float(rng.uniform(4.0, 7.0)),
            10.0,
            **(
                {"dynamics": "unicycle", "heading": float(k), "omega_max": 3.0}
                if uni and k % 2
                else {}
            ),
        )
        for k, spot in enumerate(spots)
    )
    return Scenario(
        name=f"ring_{n}_{seed}",
        robots=robots,
        tasks=(Task((0.0, 0.0), 20.0, 2.0 * ring / 10.0 + 10.0), Task((ring, 0.0), 15.0, 30.0)),
        sensing=Sensing(range=70.0),
        obstacles=(Obstacle((0.5 * ring, 0.0), 10.0, velocity=(1.0, 2.0)),),
        targets=tuple(Target((float(ring * math.cos(a)), 0.0)) for a in (0.1, 2.0, 4.0)),
        **extra,
    )


def _rollout(scenario, grid, monkeypatch, steps=12, batch=2, mode="velocity"):
    monkeypatch.setattr(nb, "GRID_MIN_ROBOTS", 2 if grid else 10**9)
    env = BatchedEnv(scenario, batch, action_mode=mode, randomize=20.0, engine="reference")
    first = env.reset(seed=3)
    rng = np.random.default_rng(7)
    out = [first.obs]
    for _ in range(steps):
        tr = env.step(rng.uniform(-1.0, 1.0, (batch, env.n_robots, 2)))
        res = tr.output.result
        ev = tr.output.events
        rows = [
            np.concatenate([res.problem.G[p], res.problem.b[p, :, None]], -1)[res.problem.valid[p]]
            for p in range(res.problem.size)
        ]
        out += [tr.obs, tr.reward, tr.state.x, tr.state.alpha, tr.state.held, tr.output.u]
        out += [res.status, ev.robot_collision, ev.robot_clearance, ev.obstacle_clearance]
        out += [np.concatenate(rows), res.slack[res.problem.valid]]
        out += [res.problem.kind[res.problem.valid], res.problem.index[res.problem.valid]]
    return out


def _assert_same(scenario, monkeypatch, **kwargs):
    dense = _rollout(scenario, False, monkeypatch, **kwargs)
    grid = _rollout(scenario, True, monkeypatch, **kwargs)
    assert len(dense) == len(grid)
    for k, (a, b) in enumerate(zip(dense, grid, strict=True)):
        np.testing.assert_array_equal(a, b, err_msg=f"entry {k}")


@pytest.mark.parametrize("name", BUILT_INS)
def test_grid_path_equals_dense_on_built_ins(name, monkeypatch):
    _assert_same(name, monkeypatch)


@pytest.mark.parametrize("seed", range(3))
def test_grid_path_equals_dense_on_seeded_families(seed, monkeypatch):
    for scenario in (
        families.blocked(seed),
        families.unblocked(seed),
        families.failure(seed),
        families.crossing_paths(seed),
        families.as_unicycles(families.unblocked(seed), seed),
    ):
        _assert_same(scenario, monkeypatch, steps=8)


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"failures": (Failure(0, 0.1), Failure(5, 0.0)), "communication": Communication(60.0)},
        {"communication": Communication(None, dropout=0.3), "unicycles": True},
    ],
    ids=["plain", "failures+range", "dropout+unicycles"],
)
def test_grid_path_equals_dense_on_large_swarms(extra, monkeypatch):
    """N = 90 > GRID_MIN_ROBOTS: clustered and isolated robots (the dense fallbacks run)."""
    _assert_same(_ring(90, 11, **extra), monkeypatch, steps=6, batch=2)


def test_robot_contacts_match_clearances_when_no_pair_is_near(monkeypatch):
    """Robots farther apart than the cutoff: the smallest gap comes from the dense fallback."""
    monkeypatch.setattr(nb, "GRID_MIN_ROBOTS", 2)
    world = World.from_scenario(_ring(70, 0))
    x = np.stack(np.meshgrid(np.arange(10.0), np.arange(7.0)), -1).reshape(1, -1, 2) * 500.0
    x = np.concatenate([x, x + np.array([0.0, 9.0])])  # second copy: overlapping robots
    x[1, 1] = x[1, 0]
    contact, smallest = world.robot_contacts(x)
    gap_rr, _ = world.clearances(x, np.zeros(2))
    np.testing.assert_array_equal(contact, np.any(gap_rr < 0.0, axis=-1))
    np.testing.assert_array_equal(smallest, np.min(gap_rr, axis=(1, 2)))
    assert not contact[0].any() and contact[1, 0] and contact[1, 1]


def test_grid_is_used_above_the_threshold():
    world = World.from_scenario(_ring(nb.GRID_MIN_ROBOTS, 1))
    state = initial_state(world, world.x0[None])
    assert world.near_gaps(state.x, 50.0) is not None
    assert world.near_gaps(state.x[:, : nb.GRID_MIN_ROBOTS - 1], 50.0) is None
    bad = state.x.copy()
    bad[0, 0] = np.nan
    assert world.near_gaps(bad, 50.0) is None


@pytest.mark.parametrize("k", [0, 2, 4, 7])
def test_nearest_slots_follow_distance_then_index(k):
    """The observation slots: k nearest valid entries by (distance, index), padded with zeros."""
    from splitcbf_env.core.observations import _nearest

    rng = np.random.default_rng(k)
    feat = rng.normal(size=(3, 4, 6, 2))
    dist = rng.integers(0, 3, size=(3, 4, 6)).astype(float)  # many ties
    ok = rng.uniform(size=(3, 4, 6)) < 0.7
    got = _nearest(feat, dist, ok, k).reshape(3, 4, k, 3)
    for b in range(3):
        for i in range(4):
            keep = sorted((dist[b, i, e], e) for e in range(6) if ok[b, i, e])[:k]
            want = np.zeros((k, 3))
            for s, (_, e) in enumerate(keep):
                want[s] = (*feat[b, i, e], 1.0)
            np.testing.assert_array_equal(got[b, i], want)


def test_grid_neighbours_leave_out_non_finite_robots_and_coarsen_wide_teams():
    """The compiled cell lists: ascending neighbours equal to brute force, with NaN and inf
    positions (in no cell) and a team 1e12 wide (more cells than the grid allows)."""
    from splitcbf_env.fused.grid import neighbours

    rng = np.random.default_rng(4)
    x = rng.uniform(-100.0, 100.0, (300, 2))
    x[:40] = rng.uniform(-1e12, 1e12, (40, 2))
    x[5], x[7, 0], x[9, 1] = np.nan, np.inf, -np.inf
    start, nbr = neighbours(x, 15.0)
    with np.errstate(invalid="ignore"):
        d2 = np.sum((x[:, None] - x[None]) ** 2, axis=-1)
    for i in range(len(x)):
        want = [j for j in range(len(x)) if j != i and d2[i, j] <= 15.0**2]
        assert nbr[start[i] : start[i + 1]].tolist() == want
