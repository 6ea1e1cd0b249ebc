"""The compiled observations and rewards against the documented layout and reward terms,
computed here robot by robot (``core/observations.py``'s table, ``core/rewards.py``), on seeded
rollouts of ``BatchedEnv`` (built-ins, families with moving obstacles, unicycles, failures and
limited communication, observation slots from none to more than there are entries, team and
per-robot rewards). The recorded episodes (``tests/test_pinned.py``) guard the numbers.
"""

from dataclasses import replace

import numpy as np
import pytest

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
from splitcbf_env.core.observations import ObservationConfig, ObservationLayout, world_frame
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.fused.sums import pairwise_sum

NONE = ObservationConfig(teammates=0, obstacles=0, targets=0)
MANY = ObservationConfig(teammates=12, obstacles=5, targets=20)  # more slots than entries


def _slots(entries, k, width):
    """The k nearest ``(key, index, features)`` entries, present flag appended, zero padded."""
    out = np.zeros((k, width + 1))
    for s, (_, _, feat) in enumerate(sorted(entries, key=lambda q: (q[0], q[1]))[:k]):
        out[s, :width], out[s, width] = feat, 1.0
    return out.ravel()


def _by_hand(env, state, u_prev):
    """Every robot's observation vector from the layout table, one robot at a time."""
    world, cfg, s = env.world, env.options.observation, env.scenario
    centre, scale = world_frame(world)
    rng = s.sensing.range
    b, n = state.x.shape[:2]
    layout = ObservationLayout.of(world, cfg)
    obs = np.zeros((b, n, layout.size))
    for e in range(b):
        o_centre = world.obstacle_centers(state.t[e : e + 1])[0]
        for i in range(n):
            x = state.x[e, i]
            seen_v = state.v[e, i] if world.accel[i] > 0.0 else u_prev[e, i]  # §9.8's state v
            parts = [(x - centre) / scale, seen_v / world.v_max[i]]
            parts.append([(s.horizon - state.t[e]) / s.horizon])
            for m in range(world.n_tasks):
                parts.append((world.task_center[m] - x) / scale)
                parts.append([state.h[e, m, i] / world.deadline[m], state.alpha[e, m, i]])
                parts.append([state.satisfied[e, m], state.warning[e, m]])
            mates = []
            for j in range(n):
                if j != i:
                    d = state.x[e, j] - x  # ties by distance in world units, then index
                    mates.append((d @ d, j, d / scale))
            parts.append(_slots(mates, cfg.teammates, 2))
            obstacles = []
            for q, r in enumerate(world.obstacle_radius):
                rel = (o_centre[q] - x) / scale
                surface = np.sqrt(rel @ rel) * scale - r
                if surface <= rng:
                    obstacles.append((surface, q, [*rel, r / scale]))
            parts.append(_slots(obstacles, cfg.obstacles, 3))
            targets = []
            for q, p in enumerate(world.targets):
                rel = (p - x) / scale
                d = np.sqrt(rel @ rel) * scale
                if d <= rng and not state.detected[e, q]:
                    targets.append((d, q, rel))
            parts.append(_slots(targets, cfg.targets, 2))
            obs[e, i] = np.concatenate([np.ravel(p) for p in parts])
    return np.clip(obs, -1.0, 1.0)


def _rewards_by_hand(env, state, u, step):
    """Eq. of ``core/rewards.py`` term by term: team gains shared, or per robot."""
    world, cfg = env.world, env.options.reward
    b, n = state.x.shape[:2]
    energy = np.sum(u**2, axis=-1) / world.v_max**2 * world.dt
    out = np.zeros((b, n))
    det2 = env.scenario.sensing.detection_radius**2
    for e in range(b):
        missed = cfg.miss_penalty * step.missed[e].sum()
        if cfg.team:
            gain = cfg.target * step.detected[e].sum() + cfg.task_bonus * step.satisfied[e].sum()
            out[e] = gain - missed - cfg.energy * energy[e].mean()
            continue
        for i in range(n):
            found = sum(
                bool(step.detected[e, q]) and np.sum((state.x[e, i] - p) ** 2) <= det2
                for q, p in enumerate(world.targets)
            )
            solved = sum(
                bool(step.satisfied[e, m]) and state.satisfied_by[e, m] == i
                for m in range(world.n_tasks)
            )
            r = cfg.target * found + cfg.task_bonus * solved - cfg.energy * energy[e, i]
            out[e, i] = r - missed
    return out


def _check_coverage(env, state, grad):
    """dH/dx (eq. 12's coverage term) against central differences of H over the targets each
    robot senses and nobody has detected."""
    world, sensing = env.world, env.scenario.sensing
    diff = state.x[:, :, None] - world.targets[None, None]
    seen = (np.sum(diff**2, axis=-1) <= sensing.range**2) & ~state.detected[:, None]

    def coverage(x):
        d = x[:, :, None] - world.targets[None, None]
        return np.sum(np.exp(-np.sum(d**2, axis=-1) / (2.0 * sensing.sigma**2)) * seen, axis=-1)

    eps = 1e-5 * sensing.sigma
    for axis in range(2):
        step = np.zeros(2)
        step[axis] = eps
        fd = (coverage(state.x + step) - coverage(state.x - step)) / (2.0 * eps)
        np.testing.assert_allclose(grad[..., axis], fd, rtol=1e-5, atol=1e-9 / sensing.sigma)


def _rollout(env, steps, seed, seek=False):
    """Seeded random actions in [-1.2, 1.2]; every transition checked; event counts.

    With ``seek`` the actions add the unit coverage gradient (robots head for targets).
    """
    rng = np.random.default_rng(seed)
    tr = env.reset(seed=seed)
    layout = ObservationLayout.of(env.world, env.options.observation)
    assert tr.obs.dtype == np.float32 and tr.obs.shape[-1] == layout.size
    np.testing.assert_allclose(tr.obs, _by_hand(env, tr.state, np.zeros(tr.state.x.shape)), 0, 1e-6)
    counts = np.zeros(3, dtype=np.int64)
    for _ in range(steps):
        action = rng.uniform(-1.2, 1.2, (env.num_envs, env.n_robots, 2))
        if seek:
            grad = tr.info["coverage_grad"]
            norm = np.linalg.norm(grad, axis=-1, keepdims=True)
            action = 0.3 * action + np.divide(grad, norm, out=np.zeros_like(grad), where=norm > 0)
        tr = env.step(action)
        u = np.asarray(tr.step.u)
        np.testing.assert_allclose(tr.obs, _by_hand(env, tr.state, u), 0, 1e-6)
        np.testing.assert_allclose(tr.reward, _rewards_by_hand(env, tr.state, u, tr.step), 0, 1e-12)
        _check_coverage(env, tr.state, tr.info["coverage_grad"])
        ev = tr.step
        counts += [ev.satisfied.sum(), ev.missed.sum(), ev.detected.sum()]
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
def test_observations_and_rewards_by_hand_on_rollouts(k, case):
    """20 steps per case; action mode, starts, failures, slots and reward mode vary by case."""
    env = BatchedEnv(
        case[1](),
        2,
        action_mode=("coverage", "velocity")[k % 2],
        randomize=(0.0, 5.0, 20.0)[k % 3],
        failure_rate=(0.0, 0.05)[(k // 2) % 2],
        observation=(ObservationConfig(), NONE, MANY)[k % 3],
        reward=RewardConfig(team=k % 4 != 3),
    )
    _rollout(env, 20, seed=k)


@pytest.mark.parametrize(
    ("scenario", "team", "failure_rate"),
    [("search", False, 0.0), ("multi_task", True, 0.0), ("paper_s2", False, 0.05)],
)
def test_rewards_by_hand_over_whole_episodes(scenario, team, failure_rate):
    """Whole episodes, so the rollout's own detections, satisfactions and misses occur."""
    reward = RewardConfig(target=2.0, energy=0.3, task_bonus=5.0, miss_penalty=7.0, team=team)
    env = BatchedEnv(scenario, 2, randomize=5.0, failure_rate=failure_rate, reward=reward)
    counts = _rollout(env, env.max_cycles, seed=11, seek=True)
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
def test_a_large_team_with_exact_ties(observation):
    """N = 70 on a lattice: the teammate slots by distance, then index, over the grid."""
    env = BatchedEnv(_lattice_team(), 2, action_mode="velocity", observation=observation)
    tr = env.reset(seed=0)
    layout = ObservationLayout.of(env.world, observation)
    present = layout.field(tr.obs, "teammates", "present")
    assert np.all(present == 1.0)
    # robot 0 at a corner: its nearest are robots 1 and 10 (tied at 25, lower index first)
    dx = layout.field(tr.obs, "teammates", "dx")[0, 0]
    dy = layout.field(tr.obs, "teammates", "dy")[0, 0]
    assert dx[0] > 0 and dy[0] == 0 and dx[1] == 0 and dy[1] > 0
    _rollout(env, 4, seed=1)


def test_pairwise_sum_is_numpys_sum():
    """numpy's pairwise float64 summation, bit for bit, for every length up to 300."""
    rng = np.random.default_rng(0)
    for n in range(1, 301):
        a = rng.random((2, n)) * 10.0 ** rng.uniform(-8.0, 8.0, (2, n))
        assert pairwise_sum(a[1], 0, n) == np.sum(a[1])
        assert pairwise_sum(a[0], 0, n) / n == a.mean(axis=-1)[0]
