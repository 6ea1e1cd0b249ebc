"""The compiled observation, reward and coverage kernels give the numpy path's numbers.

Observations bit for bit (float32), rewards and coverage gradients to 1e-12, on seeded rollouts
of the reference ``BatchedEnv`` (built-ins, families with moving obstacles, unicycles, failures
and limited communication, observation slots from none to more than there are entries, per-robot
rewards, a 70-robot team against the numpy grid path) and on states whose flags, times,
positions and events are redrawn at random.
"""

from dataclasses import replace

import numpy as np
import pytest
from numba import njit

from splitcbf_env import families
from splitcbf_env.config import (
    BUILTIN_SCENARIOS,
    Communication,
    Obstacle,
    Robot,
    Scenario,
    Sensing,
    Target,
    Task,
)
from splitcbf_env.core.neighbours import use_grid
from splitcbf_env.core.nominal import coverage_gradient
from splitcbf_env.core.observations import ObservationConfig, observe
from splitcbf_env.core.rewards import RewardConfig, rewards
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.layout import allocate, pack, to_state
from splitcbf_env.fused.observe import coverage_copy, observe_copy, reward_copy
from splitcbf_env.fused.sums import pairwise_sum

NONE = ObservationConfig(teammates=0, obstacles=0, targets=0)
MANY = ObservationConfig(teammates=12, obstacles=5, targets=20)  # more slots than entries


@njit  # not cached: numba's cache of a caller does not see its callees change
def _run(c, s, out):
    for e in range(s.x.shape[0]):
        observe_copy(c, s, e, out)
        reward_copy(c, s, e, out)
        coverage_copy(c, s, e, out)


def _kernels(env, state, u, events, reward=None):
    """The three kernels on ``state`` after a step that applied ``u`` with ``events``."""
    c = pack(
        env.world,
        velocity_mode=env.action_mode == "velocity",
        observation=env.options.observation,
        reward=reward or env.options.reward,
    )
    _, out = allocate(c, env.num_envs)
    out.u[:] = u
    if events is not None:
        out.satisfied[:], out.missed[:] = events.satisfied, events.missed
        out.detected[:] = events.detected
    _run(c, to_state(state), out)
    return out


def _assert_obs(got, want):
    assert got.dtype == want.dtype == np.float32 and got.shape == want.shape
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))


def _check(env, tr, u):
    """The kernels on a transition against what the env returned with it."""
    out = _kernels(env, tr.state, u, None if tr.output is None else tr.output.events)
    _assert_obs(out.obs, tr.obs)
    np.testing.assert_allclose(out.coverage_grad, tr.info["coverage_grad"], rtol=0, atol=1e-12)
    if tr.output is not None:
        np.testing.assert_array_equal(out.reward, tr.reward)


def _around(rng, points, reach):
    """One of ``points`` ``(B, E, 2)`` per robot, moved by ``reach`` ``(B, N)`` in a random direction."""
    b, n = reach.shape
    pick = points[np.arange(b)[:, None], rng.integers(points.shape[1], size=(b, n))]
    angle = rng.uniform(0.0, 2.0 * np.pi, (b, n))
    return pick + reach[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)


def _redrawn(env, tr, rng):
    """The transition's state and events with flags, times, some positions and events redrawn.

    Robots are moved onto, next to and around targets and moving obstacles (inside and outside
    the detection radius and the sensing range).
    """
    s, ev, world = tr.state, tr.output.events, env.world
    b, n = s.x.shape[:2]
    m, t = s.satisfied.shape[1], s.detected.shape[1]
    sensing = env.scenario.sensing
    time = rng.uniform(0.0, 1.2 * env.scenario.horizon, b)
    x = s.x.copy()
    if t:
        reach = rng.choice([0.0, 0.5, 1.2], size=(b, n)) * sensing.detection_radius
        reach = np.where(rng.random((b, n)) < 0.3, 0.9 * sensing.range, reach)
        near = _around(rng, np.broadcast_to(world.targets, (b, t, 2)), reach)
        x = np.where(rng.random((b, n, 1)) < 0.4, near, x)
    if world.obstacle_radius.size:
        reach = np.max(world.obstacle_radius) + rng.uniform(0.0, 1.1 * sensing.range, (b, n))
        near = _around(rng, world.obstacle_centers(time), reach)
        x = np.where(rng.random((b, n, 1)) < 0.3, near, x)
    x[:, -1] = x[:, 0]  # a teammate at distance 0, and equal distances to it and robot 0
    state = replace(
        s,
        x=x,
        t=time,
        satisfied=rng.random((b, m)) < 0.5,
        satisfied_by=rng.integers(-1, n, (b, m)),
        warning=rng.random((b, m)) < 0.3,
        detected=rng.random((b, t)) < 0.5,
    )
    events = replace(
        ev,
        satisfied=rng.random((b, m)) < 0.5,
        missed=rng.random((b, m)) < 0.3,
        detected=rng.random((b, t)) < 0.5,
    )
    return state, events


def _check_redrawn(env, tr, rng):
    """The kernels on a redrawn state against the numpy functions, in both reward modes."""
    state, events = _redrawn(env, tr, rng)
    u = tr.output.u
    obs = observe(env.world, state, u, env.options.observation)
    grad = coverage_gradient(env.world, state)
    for team in (True, False):
        cfg = RewardConfig(target=2.0, energy=0.3, task_bonus=5.0, miss_penalty=7.0, team=team)
        out = _kernels(env, state, u, events, cfg)
        _assert_obs(out.obs, obs)
        np.testing.assert_allclose(out.coverage_grad, grad, rtol=0, atol=1e-12)
        want = rewards(env.world, state, u, events, cfg)
        np.testing.assert_array_equal(out.reward, want)


def _rollout(env, steps, seed, redraw_every=10, seek=False):
    """Seeded random actions in [-1.2, 1.2]; every transition checked; event counts.

    With ``seek`` the actions add the unit coverage gradient (robots head for targets).
    """
    rng = np.random.default_rng(seed)
    tr = env.reset(seed=seed)
    _check(env, tr, np.zeros((env.num_envs, env.n_robots, 2)))
    counts = np.zeros(3, dtype=np.int64)
    for k in range(steps):
        action = rng.uniform(-1.2, 1.2, (env.num_envs, env.n_robots, 2))
        if seek:
            grad = tr.info["coverage_grad"]
            norm = np.linalg.norm(grad, axis=-1, keepdims=True)
            action = 0.3 * action + np.divide(grad, norm, out=np.zeros_like(grad), where=norm > 0)
        tr = env.step(action)
        _check(env, tr, tr.output.u)
        ev = tr.output.events
        counts += [ev.satisfied.sum(), ev.missed.sum(), ev.detected.sum()]
        if k % redraw_every == 0:
            _check_redrawn(env, tr, np.random.default_rng([seed, k]))
    return counts


FAMILIES = {
    "family_unblocked": lambda: families.unblocked(3),
    "family_blocked": lambda: families.blocked(4),
    "family_failure": lambda: families.failure(5),
    "crossing_moving": lambda: families.crossing_paths(6, moving=True),
    "unicycles": lambda: families.as_unicycles(families.unblocked(7), 7),
    "limited_comm": lambda: replace(
        families.failure(8), communication=Communication(range=100.0, dropout=0.1)
    ),
}
CASES = [(name, lambda name=name: name) for name in BUILTIN_SCENARIOS] + list(FAMILIES.items())


@pytest.mark.parametrize(("k", "case"), list(enumerate(CASES)), ids=[n for n, _ in CASES])
def test_kernels_match_the_numpy_path_on_rollouts(k, case):
    """40 steps per case; action mode, starts, failures, slots and reward mode vary by case."""
    env = BatchedEnv(
        case[1](),
        4,
        action_mode=("coverage", "velocity")[k % 2],
        randomize=(0.0, 5.0, 20.0)[k % 3],
        failure_rate=(0.0, 0.05)[(k // 2) % 2],
        observation=(ObservationConfig(), NONE, MANY)[k % 3],
        reward=RewardConfig(team=k % 4 != 3),
        engine="reference",
    )
    _rollout(env, 40, seed=k)


@pytest.mark.parametrize(
    ("scenario", "team", "failure_rate"),
    [("search", False, 0.0), ("multi_task", True, 0.0), ("paper_s2", False, 0.05)],
)
def test_rewards_match_over_whole_episodes(scenario, team, failure_rate):
    """Whole episodes, so the rollout's own detections, satisfactions and misses occur."""
    reward = RewardConfig(team=team)
    env = BatchedEnv(
        scenario, 4, randomize=5.0, failure_rate=failure_rate, reward=reward, engine="reference"
    )
    counts = _rollout(env, env.max_cycles, seed=11, redraw_every=50, seek=True)
    assert counts[0] > 0 and (counts[1] > 0 or counts[2] > 0)


def _lattice_team(rows=7, cols=10, spacing=25.0):
    """70 robots on a lattice (exact distance ties), targets, a moving and a still obstacle."""
    robots = tuple(
        Robot((spacing * (q % cols), spacing * (q // cols)), 5.0, 10.0) for q in range(rows * cols)
    )
    centre = (spacing * (cols - 1) / 2.0, spacing * (rows - 1) / 2.0)
    return Scenario(
        name="lattice_70",
        robots=robots,
        tasks=(Task(centre, 20.0, 25.0), Task((-60.0, centre[1]), 15.0, 30.0)),
        sensing=Sensing(range=60.0, detection_radius=20.0),
        obstacles=(
            Obstacle((centre[0], -80.0), 10.0, velocity=(2.0, 3.0)),
            Obstacle((cols * spacing + 40.0, 0.0), 8.0),
        ),
        targets=tuple(Target((spacing * q + 7.0, 11.0 * (q % 5))) for q in range(9)),
    )


@pytest.mark.parametrize("observation", [ObservationConfig(), ObservationConfig(teammates=9)])
def test_a_large_team_matches_the_grid_path(observation):
    """N = 70: the dense kernel against numpy's grid path for the teammate slots."""
    env = BatchedEnv(
        _lattice_team(), 2, action_mode="velocity", observation=observation, engine="reference"
    )
    tr = env.reset(seed=0)
    assert use_grid(tr.state.x)
    _check(env, tr, np.zeros((2, env.n_robots, 2)))
    _rollout(env, 8, seed=1, redraw_every=4)


def test_pairwise_sum_is_numpys_sum():
    """numpy's pairwise float64 summation, bit for bit, for every length up to 300."""
    rng = np.random.default_rng(0)
    for n in range(1, 301):
        a = rng.random((2, n)) * 10.0 ** rng.uniform(-8.0, 8.0, (2, n))
        assert pairwise_sum(a[1], 0, n) == np.sum(a[1])
        assert pairwise_sum(a[0], 0, n) / n == a.mean(axis=-1)[0]
