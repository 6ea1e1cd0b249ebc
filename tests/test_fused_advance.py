"""The compiled motion/events/coefficient stage equals the numpy ``move`` + ``engine.advance``."""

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
from splitcbf_env.core.world import move
from splitcbf_env.engine import advance
from splitcbf_env.fused.advance import advance_copy
from splitcbf_env.fused.layout import allocate, pack, to_state
from splitcbf_env.fused.sums import np_sum

FLOAT_FIELDS = ("t", "x", "alpha", "satisfied_at", "h", "heading", "fail_at", "held")
EXACT_FIELDS = ("k", "satisfied", "satisfied_by", "missed", "detected", "warning", "failed")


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


def _check(world, consts, state, u, ref=None, ref_out=None, where=""):
    """The kernel on (state, u) against the numpy stage (or the env's own step ``ref``)."""
    motion = move(world, state, u)
    if ref is None:
        t_new = np.asarray((state.k + 1) * world.dt, dtype=np.float64)
        ref, events = advance(world, state, motion.x, motion.heading, t_new)
    else:
        events = ref_out.events
        np.testing.assert_array_equal(motion.u, ref_out.u)
    new, out = _kernel(consts, state, u)
    # single integrators: bit for bit (+ - * / sqrt, sorts and sums in numpy's order); unicycles
    # to 1e-12: numpy's SIMD arctan2 and tan differ from libm's by an ulp, and a unicycle's u is
    # (p[k+1] - p[k]) / dt, which turns an ulp of p into ulp(p) / dt (1e-12 at |p| ~ 300);
    # the local protocol's shares to 1e-12: a robot's sum over its links is sequential, numpy's
    # over the dense row pairwise (an ulp apart, far below eq. 10's switch tolerance)
    uni = bool(np.any(world.unicycle))
    atol, rtol = (1e-12, 1e-12) if uni else (0.0, 0.0)
    local = 1e-12 if world.scenario.communication is not None else atol
    for f in FLOAT_FIELDS:
        tol = max(atol, local) if f in ("alpha", "held") else atol
        np.testing.assert_allclose(getattr(new, f), getattr(ref, f), 0, tol, err_msg=where + f)
    for f in (*EXACT_FIELDS, "link_seed"):
        np.testing.assert_array_equal(getattr(new, f), getattr(ref, f), err_msg=where + f)
    np.testing.assert_allclose(out.u, motion.u, rtol, atol, err_msg=where + "u")
    np.testing.assert_allclose(out.u_unicycle, motion.u_unicycle, 0, atol, err_msg=where + "uv")
    for f in ("satisfied", "missed", "detected"):
        np.testing.assert_array_equal(getattr(out, f), getattr(events, f), err_msg=where + f)
    hit = events.robot_collision | events.obstacle_collision
    np.testing.assert_array_equal(out.collision, hit, err_msg=where + "collision")
    for f in ("robot_collision", "obstacle_collision", "connectivity_lost"):
        np.testing.assert_array_equal(getattr(out, f), getattr(events, f), err_msg=where + f)
    np.testing.assert_array_equal(out.failed_now, events.failed, err_msg=where + "failed_now")
    for f in ("robot_clearance", "obstacle_clearance"):
        np.testing.assert_allclose(getattr(out, f), getattr(events, f), 0, atol, err_msg=where + f)
    return events


def _sweep(scenario, *, seed, mode, steps=None, failure_rate=0.0, randomize=15.0, batch=4):
    """Roll out the numpy env with random actions; check the kernel at every step.

    Returns how many task satisfactions, misses, failures and collisions the rollout saw.
    """
    env = BatchedEnv(
        scenario,
        batch,
        action_mode=mode,
        randomize=randomize,
        failure_rate=failure_rate,
        engine="reference",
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
        u = np.where(state.failed[..., None], 0.0, tr.output.result.u.reshape(state.x.shape))
        ev = _check(env.world, consts, state, u, tr.state, tr.output, f"{scenario} step {k}: ")
        hit = ev.robot_collision | ev.obstacle_collision
        seen += [ev.satisfied.sum(), ev.missed.sum(), ev.failed.sum(), hit.sum()]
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


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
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
def test_a_team_of_70_against_the_grid_path(extra):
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
