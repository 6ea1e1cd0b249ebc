"""The compiled motion, events and coefficient stage (``advance_copy``) against the model's rules
computed here: the exact motion of single integrators and unicycles (docs/model.md §1, §9.4),
eq. 6's h, the outcome rules and failures (§8, §9.1), and the splitting invariants (sum of
alpha with hand-over, alpha + held under limited communication, §3, §9.2), at every step of
seeded rollouts of the env and at inputs off the filter's output (clipped unicycles, large
steps). The recorded episodes (``tests/test_pinned.py``) guard the numbers themselves.
"""

import math
from dataclasses import replace

import numpy as np
import pytest
from numba import njit

from splitcbf_env import BatchedEnv, families
from splitcbf_env.config import (
    BUILTIN_SCENARIOS,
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
from splitcbf_env.fused.advance import advance_copy
from splitcbf_env.fused.layout import allocate, pack, to_state
from splitcbf_env.fused.sums import np_sum


@njit  # not cached: a cached caller does not see changes in the kernels it calls
def _advance_all(c, s, out, new):
    for e in range(s.k.shape[0]):
        advance_copy(c, s, e, out, new)


@njit  # not cached: a cached caller does not see changes in the kernels it calls
def _sum(a):
    return np_sum(a)


def _kernel(consts, state, u):
    new, out = allocate(consts, state.x.shape[0])
    out.u_filter[:] = u
    _advance_all(consts, to_state(state), out, new)
    return new, out


def _check_motion(world, state, u, new, out):
    """x + dt u for single integrators; a clipped exact arc for unicycles."""
    dt, uni = world.dt, world.unicycle
    si = ~uni
    np.testing.assert_array_equal(new.x[:, si], state.x[:, si] + dt * u[:, si])
    np.testing.assert_array_equal(out.u[:, si], u[:, si])
    np.testing.assert_array_equal(new.heading[:, si], state.heading[:, si])
    assert np.all(np.isnan(out.u_unicycle[:, si]))
    if not uni.any():
        return
    v, omega = out.u_unicycle[:, uni, 0], out.u_unicycle[:, uni, 1]
    assert np.all(np.abs(v) <= world.v_max[uni]) and np.all(np.abs(omega) <= world.omega_max[uni])
    turned = state.heading[:, uni] + omega * dt
    np.testing.assert_allclose(np.cos(new.heading[:, uni]), np.cos(turned), 0, 1e-12)
    np.testing.assert_allclose(np.sin(new.heading[:, uni]), np.sin(turned), 0, 1e-12)
    arc = np.hypot(*np.moveaxis(new.x[:, uni] - state.x[:, uni], -1, 0))
    np.testing.assert_allclose(arc, np.abs(v * dt * np.sinc(omega * dt / (2 * np.pi))), 0, 1e-9)
    look = world.lookahead[uni]

    def point(x, th):
        return x[:, uni] + look[..., None] * np.stack([np.cos(th), np.sin(th)], -1)

    moved = point(new.x, new.heading[:, uni]) - point(state.x, state.heading[:, uni])
    np.testing.assert_allclose(moved, dt * out.u[:, uni], 0, 1e-9)
    free = (np.abs(v) < world.v_max[uni] - 1e-9) & (np.abs(omega) < world.omega_max[uni] - 1e-9)
    np.testing.assert_allclose(out.u[:, uni][free], u[:, uni][free], 0, 1e-9)  # the exact arc


def _check_events(world, state, new, out):
    """k, t, failures, eq. 6's h, satisfied/missed/warning and detections, by the rules."""
    t = (state.k + 1) * world.dt
    np.testing.assert_array_equal(new.k, state.k + 1)
    np.testing.assert_array_equal(new.t, t)
    failed = state.failed | (state.fail_at <= t[:, None])
    np.testing.assert_array_equal(new.failed, failed)
    np.testing.assert_array_equal(out.failed_now, failed & ~state.failed)
    look = world.lookahead
    p = new.x + look[..., None] * np.stack([np.cos(new.heading), np.sin(new.heading)], -1)
    p = np.where(world.unicycle[..., None], p, new.x)
    dist = np.linalg.norm(p[:, None] - world.task_center[None, :, None], axis=-1)
    reach = world.task_radius[:, None] - look
    h = (world.deadline[None, :, None] - t[:, None, None]) - (dist - reach) / world.speed
    np.testing.assert_allclose(new.h, h, 0, 1e-9)
    pending = ~(state.satisfied | state.missed)
    centre_d = np.linalg.norm(new.x[:, None] - world.task_center[None, :, None], axis=-1)
    inside = (centre_d < world.task_radius[:, None]) & ~failed[:, None]
    in_time = t[:, None] <= world.deadline
    sat = pending & inside.any(-1) & in_time
    miss = pending & ~sat & ~in_time
    np.testing.assert_array_equal(out.satisfied, sat)
    np.testing.assert_array_equal(out.missed, miss)
    np.testing.assert_array_equal(new.satisfied, state.satisfied | sat)
    np.testing.assert_array_equal(new.missed, state.missed | miss)
    first = np.argmax(inside, axis=-1)  # ties to the lowest index
    np.testing.assert_array_equal(new.satisfied_by, np.where(sat, first, state.satisfied_by))
    live = np.where(failed[:, None], -np.inf, new.h).max(-1) if world.n_robots else 0
    np.testing.assert_array_equal(new.warning, pending & ~sat & ~miss & (live < 0.0))
    if world.targets.size:
        td = np.sum((new.x[:, :, None] - world.targets[None, None]) ** 2, axis=-1)
        near = np.any(td <= world.scenario.sensing.detection_radius**2, axis=1)
        np.testing.assert_array_equal(out.detected, near & ~state.detected)
        np.testing.assert_array_equal(new.detected, state.detected | near)
    return sat, miss


def _check_shares(world, state, new):
    """Eq. 9-10's invariants: shares in [0, 1], none off the robots that serve, none for resolved
    tasks; they sum to 1 (alpha + held under limited communication) while a task is pending and
    someone serves it (with the global protocol)."""
    alpha, held = new.alpha, new.held
    pending = ~(new.satisfied | new.missed)
    serve = pending[..., None] & (new.h >= 0.0) & ~new.failed[:, None]
    assert np.all((alpha >= 0.0) & (alpha <= 1.0)) and np.all(held >= 0.0)
    assert np.all(alpha[~serve] == 0.0)
    assert np.all(alpha[~pending] == 0.0) and np.all(held[~pending] == 0.0)
    if world.scenario.communication is not None:
        was = (state.alpha + state.held).sum(-1)
        np.testing.assert_allclose((alpha + held).sum(-1)[pending], was[pending], 0, 1e-12)
    else:
        assert np.all(held == 0.0)
        has = serve.any(-1)
        np.testing.assert_allclose(alpha.sum(-1)[has], 1.0, 0, 1e-12)


def _check(world, consts, state, u):
    new, out = _kernel(consts, state, u)
    _check_motion(world, state, u, new, out)
    sat, miss = _check_events(world, state, new, out)
    _check_shares(world, state, new)
    return sat, miss, out


def _sweep(scenario, *, seed, mode, steps=None, failure_rate=0.0, randomize=15.0, batch=4):
    """Roll out the env with random actions; check the kernel at every step against the rules.

    Returns how many task satisfactions, misses, failures and collisions the rollout saw.
    """
    env = BatchedEnv(
        scenario, batch, action_mode=mode, randomize=randomize, failure_rate=failure_rate
    )
    consts = pack(
        env.world,
        velocity_mode=mode == "velocity",
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    seen = np.zeros(4, dtype=int)
    for k in range(steps or env.max_cycles):
        state = env.state
        tr = env.step(rng.uniform(-1.2, 1.2, (batch, env.n_robots, 2)))
        u = np.asarray(tr.step.u_filter)
        sat, miss, out = _check(env.world, consts, state, u)
        for f in ("x", "alpha", "held", "failed", "satisfied", "h"):  # the env took the same step
            np.testing.assert_array_equal(
                getattr(tr.state, f), getattr(_kernel(consts, state, u)[0], f)
            )
        seen += [sat.sum(), miss.sum(), out.failed_now.sum(), out.collision.sum()]
        if k % 7 == 0:  # off the filter's output: clipped unicycle inputs, large steps
            wild = 1.5 * u + rng.normal(0.0, 3.0, u.shape)
            _check(env.world, consts, state, np.where(state.failed[..., None], 0.0, wild))
    return seen


def _team(n, seed, **extra):
    """N robots on a ring around two tasks, a moving obstacle and targets."""
    rng = np.random.default_rng(seed)
    ring = n * 24.0 / (2.0 * math.pi)
    uni = extra.pop("unicycles", False)
    robots = tuple(
        Robot(
            (ring * math.cos(a) + rng.uniform(-1, 1), ring * math.sin(a) + rng.uniform(-1, 1)),
            float(rng.uniform(4.0, 6.0)),
            10.0,
            **({"dynamics": "unicycle", "heading": a, "omega_max": 3.0} if uni and k % 2 else {}),
        )
        for k, a in enumerate(np.linspace(0.0, 2.0 * math.pi, n, endpoint=False))
    )
    return Scenario(
        name=f"team_{n}",
        robots=robots,
        tasks=(Task((0.0, 0.0), 20.0, ring / 10.0 + 4.0), Task((ring, 0.0), 15.0, 9.0)),
        sensing=Sensing(range=70.0),
        obstacles=(Obstacle((0.5 * ring, 0.0), 10.0, velocity=(1.0, 2.0)),),
        targets=tuple(Target((float(ring * math.cos(a)), 0.0)) for a in (0.1, 2.0, 4.0)),
        horizon=12.0,
        **extra,
    )


def test_np_sum_is_numpys_sum():
    rng = np.random.default_rng(0)
    for n in range(301):
        for _ in range(4):
            a = rng.standard_normal(n) * 10.0 ** rng.integers(-8, 8, n)
            rows = np.stack([a, a[::-1]])[None]  # a (B, M, N) array summed over robots
            assert _sum(a) == np.sum(rows, axis=-1)[0, 0], n


@pytest.mark.parametrize(
    "name",
    [
        n for n in BUILTIN_SCENARIOS if n != "paper_s1_double"
    ],  # its motion is checked in test_double.py
)
def test_built_ins(name):
    mode = "velocity" if BUILTIN_SCENARIOS.index(name) % 2 else "coverage"
    seen = _sweep(name, seed=1, mode=mode)
    assert seen[0] + seen[1] > 0  # tasks resolved along the way


@pytest.mark.parametrize("seed", [0, 1])
def test_families(seed):
    mode = ("coverage", "velocity")[seed]
    for scenario in (
        families.unblocked(seed, protocol="paper"),
        families.blocked(seed),
        families.failure(seed),
        families.crossing_paths(seed, moving=True),
        families.as_unicycles(families.unblocked(seed), seed),
    ):
        _sweep(scenario, seed=seed, mode=mode, steps=150)


@pytest.mark.parametrize("protocol", ["handover", "paper"])
def test_limited_communication_and_failures(protocol):
    base = families.failure(3, protocol=protocol)
    seen = _sweep(
        replace(base, communication=Communication(range=100.0, dropout=0.2)),
        seed=2,
        mode="velocity",
        failure_rate=0.1,
    )
    assert seen[2] > 0 and seen[0] + seen[1] > 0
    scheduled = replace(
        load_scenario("failure"),
        communication=Communication(range=150.0, dropout=0.3),
        failures=(Failure(1, 0.0), Failure(2, 0.5), Failure(4, 3.0)),
    )
    seen = _sweep(scheduled, seed=5, mode="coverage", steps=120)
    assert seen[2] > 0


def test_random_failures_without_communication():
    seen = _sweep("paper_s2", seed=4, mode="velocity", failure_rate=0.2)
    assert seen[2] > 0


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"communication": Communication(60.0, dropout=0.2)},
        {"communication": Communication(None, dropout=0.3), "unicycles": True},
    ],
    ids=["grid", "range+dropout", "dropout+unicycles"],
)
def test_a_team_of_70_on_the_grid_path(extra):
    _sweep(_team(70, 0, **extra), seed=0, mode="velocity", steps=40, batch=2, randomize=6.0)


def test_the_clearance_beyond_every_near_pair_is_the_exact_minimum():
    """Sparse teams (no pair within the sensing range): the ring search finds numpy's minimum;
    a NaN position propagates as numpy's does."""
    from splitcbf_env.fused.advance import _robot_clearance

    rng = np.random.default_rng(2)
    for n, side in ((12, 2000.0), (40, 3000.0), (300, 1e5)):
        x = rng.uniform(-side, side, (n, 2))
        x[-1] = x[0] + 1e7  # a far outlier: its search ends comparing every robot
        radius = rng.uniform(2.0, 9.0, n)
        gap = np.sqrt(np.sum((x[:, None] - x[None]) ** 2, axis=-1))
        gap = gap - (radius[:, None] + radius[None]) + np.diag(np.full(n, np.inf))
        reach = 20.0 + 2.0 * radius.max()
        assert np.min(gap) > 20.0  # no pair the near-pair loop would settle
        assert _robot_clearance(x, radius, radius.max(), reach, True) == np.min(gap)
        x[3, 1] = np.nan
        assert np.isnan(_robot_clearance(x, radius, radius.max(), reach, False))


def test_kernel_state_fields_follow_world_state():
    """``layout.to_world_state`` passes the kernel arrays to ``WorldState`` by position."""
    from dataclasses import fields

    from splitcbf_env.core.world import WorldState
    from splitcbf_env.fused.layout import State

    assert State._fields == tuple(f.name for f in fields(WorldState))
