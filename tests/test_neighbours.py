"""The kernels' pairwise work over the grid (``fused/grid.py``): the grid's neighbours equal
brute force (exact ties, duplicates, non-finite positions, very wide teams), and the contacts and
smallest gaps of the compiled events (``advance_at``) equal the pairwise minimum computed here,
on the built-ins, the seeded families and large swarms, at the step's own positions and at
positions placed by hand (overlaps, teams spread far beyond the sensing range).
"""

import math

import numpy as np
import pytest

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
    load_scenario,
)
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.world import World, initial_state
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.advance import advance_at
from splitcbf_env.fused.grid import neighbours
from splitcbf_env.fused.layout import allocate, pack, to_state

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
    """Per robot, the others within ``cutoff`` (ascending)."""
    with np.errstate(invalid="ignore"):
        d = np.sqrt(np.sum((x[:, None] - x[None]) ** 2, axis=-1))
    return [np.flatnonzero((d[i] <= cutoff) & (np.arange(len(x)) != i)) for i in range(len(x))]


def _assert_neighbours(x, cutoff):
    start, nbr = neighbours(x, cutoff)
    for i, want in enumerate(_brute(x, cutoff)):
        np.testing.assert_array_equal(nbr[start[i] : start[i + 1]], want, err_msg=f"robot {i}")
    return start, nbr


@pytest.mark.parametrize(
    ("n", "side", "cutoff"),
    [(300, 1000.0, 65.0), (120, 200.0, 30.0), (1, 10.0, 5.0), (70, 50.0, 1e6), (2, 1.0, 0.0)],
)
def test_grid_neighbours_equal_brute_force(n, side, cutoff):
    _assert_neighbours(np.random.default_rng(n).uniform(-side, side, (n, 2)), cutoff)


def test_grid_neighbours_keep_exact_ties_and_duplicates():
    """A lattice at exactly the cutoff spacing, and robots on top of each other."""
    grid = np.stack(np.meshgrid(np.arange(8.0), np.arange(8.0)), -1).reshape(-1, 2) * 30.0
    x = np.concatenate([grid, grid[:5]])  # five duplicates
    start, nbr = _assert_neighbours(x, 30.0)
    assert 64 in nbr[start[0] : start[1]]  # a duplicate pair at distance 0
    assert start[10] - start[9] == 5  # an inner lattice point: four at exactly 30, one duplicate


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


def _events_at(world, x, t=0.0):
    """The compiled events of copies at centres ``x`` ``(B, N, 2)`` at time ``t``."""
    c = pack(world, velocity_mode=True, observation=ObservationConfig(), reward=RewardConfig())
    b = x.shape[0]
    state = initial_state(world, np.broadcast_to(world.x0, x.shape).copy())
    new, out = allocate(c, b)
    times = np.full(b, float(t))
    s = to_state(state)
    advance_at(c, s, x, state.heading.copy(), s.v, times, np.full(b, world.dt), out, new)
    return out


def _assert_events(world, x, t, out):
    """Contacts and smallest gaps of ``out`` against every pair and obstacle, computed here."""
    r = world.radius
    for e in range(x.shape[0]):
        d = np.sqrt(np.sum((x[e][:, None] - x[e][None]) ** 2, axis=-1))
        gap = d - (r[:, None] + r[None]) + np.diag(np.full(len(r), np.inf))
        np.testing.assert_array_equal(out.robot_collision[e], np.any(gap < 0.0, axis=-1))
        assert out.robot_clearance[e] == np.min(gap)
        if world.obstacle_radius.size:
            centre = world.obstacle_centers(np.array([t]))[0]
            og = np.sqrt(np.sum((x[e][:, None] - centre[None]) ** 2, axis=-1))
            og = og - (r[:, None] + world.obstacle_radius[None])
            np.testing.assert_array_equal(out.obstacle_collision[e], np.any(og < 0.0, axis=-1))
            assert out.obstacle_clearance[e] == np.min(og)
        hit = out.robot_collision[e] | out.obstacle_collision[e]
        np.testing.assert_array_equal(out.collision[e], hit)


def _rollout(scenario, steps=12, batch=2, mode="velocity"):
    """Random actions; every step's contacts and gaps checked; the contacts seen."""
    env = BatchedEnv(scenario, batch, action_mode=mode, randomize=20.0)
    env.reset(seed=3)
    rng = np.random.default_rng(7)
    for _ in range(steps):
        tr = env.step(rng.uniform(-1.0, 1.0, (batch, env.n_robots, 2)))
        _assert_events(env.world, tr.state.x, float(tr.state.t[0]), tr.step)
        shaken = tr.state.x + rng.normal(0.0, 8.0, tr.state.x.shape)  # contacts too
        t = float(tr.state.t[0])
        _assert_events(env.world, shaken, t, _events_at(env.world, shaken, t))


@pytest.mark.parametrize("name", BUILT_INS)
def test_contacts_and_gaps_on_built_ins(name):
    _rollout(name)


@pytest.mark.parametrize("seed", range(3))
def test_contacts_and_gaps_on_seeded_families(seed):
    for scenario in (
        families.blocked(seed),
        families.unblocked(seed),
        families.failure(seed),
        families.crossing_paths(seed),
        families.as_unicycles(families.unblocked(seed), seed),
    ):
        _rollout(scenario, steps=8)


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"failures": (Failure(0, 0.1), Failure(5, 0.0)), "communication": Communication(60.0)},
        {"communication": Communication(None, dropout=0.3), "unicycles": True},
    ],
    ids=["plain", "failures+range", "dropout+unicycles"],
)
def test_contacts_and_gaps_on_large_swarms(extra):
    """N = 90: clustered and isolated robots (the ring search beyond the near pairs runs)."""
    _rollout(_ring(90, 11, **extra), steps=6, batch=2)


def test_contacts_and_gaps_when_no_pair_is_near():
    """Robots 500 apart (no pair within the sensing range) and a copy with overlapping robots."""
    world = World.from_scenario(_ring(70, 0))
    x = np.stack(np.meshgrid(np.arange(10.0), np.arange(7.0)), -1).reshape(1, -1, 2) * 500.0
    x = np.concatenate([x, x + np.array([0.0, 9.0])])  # second copy: overlapping robots
    x[1, 1] = x[1, 0]
    out = _events_at(world, x)
    _assert_events(world, x, 0.0, out)
    assert not out.robot_collision[0].any() and out.robot_collision[1, :2].all()
    assert out.robot_clearance[1] == -(world.radius[0] + world.radius[1])


def test_a_built_in_contact_by_hand():
    """paper_s1 with robot 1 moved onto robot 0: both collide, the gap is minus their radii."""
    world = World.from_scenario(load_scenario("paper_s1"))
    x = world.x0[None].copy()
    x[0, 1] = x[0, 0]
    out = _events_at(world, x)
    assert out.robot_collision[0, :2].all() and not out.robot_collision[0, 2:].any()
    assert out.robot_clearance[0] == -(world.radius[0] + world.radius[1])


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
