"""Moving obstacles and unicycle robots (docs/dynamics.md): model, filter, world step, outputs."""

import dataclasses
import warnings
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import pytest
from stepping import step

from splitcbf_env import BatchedEnv, families, load_scenario
from splitcbf_env.agents import CBFBaseline
from splitcbf_env.config import DYNAMICS, FastObstacleWarning, Obstacle, Robot, Scenario, Task
from splitcbf_env.core.observations import (
    ObservationConfig,
    ObservationLayout,
    world_frame,
)
from splitcbf_env.core.starts import random_start
from splitcbf_env.core.unicycle import heading_vector, point_speed, turn_bound
from splitcbf_env.core.world import World, initial_state
from splitcbf_env.fused.barriers import BARRIERS
from splitcbf_env.fused.models import MODELS
from splitcbf_env.safety.problem import FilterStatus, RowKind
from splitcbf_env.simulate import simulate

DT = 0.05


UNICYCLE = MODELS[DYNAMICS.index("unicycle")]  # the model entry (fused/models/unicycle.py)


class UnicycleConsts(NamedTuple):
    """The fields of ``fused/layout.py: Consts`` the unicycle entry reads, per robot."""

    dt: float
    v_max: np.ndarray
    omega_max: np.ndarray
    lookahead: np.ndarray
    turn_half: np.ndarray
    turn_ymax: np.ndarray


def unicycles(n, v_max, omega_max, look):
    """:class:`UnicycleConsts` of ``n`` robots with the same constants."""
    half, y_max = turn_bound(v_max, omega_max, look, DT)
    each = (np.full(n, float(v)) for v in (v_max, omega_max, look, half, y_max))
    return UnicycleConsts(DT, *each)


def polygon(c, heading):
    """The model's input rows at ``heading`` ``(N,)``: G ``(N, 6, 2)``, b ``(N, 6)``."""
    rows = np.array(
        [
            [UNICYCLE.input_row(c, heading, None, i, r) for r in range(UNICYCLE.inputs)]
            for i in range(len(heading))
        ]
    )
    return rows[..., :2], rows[..., 2]


def move(c, x, heading, u):
    """The model's step of each robot under ``u`` ``(N, 2)``: centres, headings, the control
    point's mean velocity and (v, omega)."""
    out = np.array(
        [UNICYCLE.move(c, i, *x[i], heading[i], 0.0, 0.0, *u[i]) for i in range(len(heading))]
    )
    return out[:, :2], out[:, 2], out[:, 3:5], out[:, 5], out[:, 6]


def euler(x, theta, v, omega, dt, substeps=20000):
    """Fine forward-Euler integration of x' = v e(theta), theta' = omega."""
    h = dt / substeps
    for _ in range(substeps):
        x = x + h * v[..., None] * heading_vector(theta)
        theta = theta + h * omega
    return x, theta


def test_the_arc_matches_fine_euler_integration():
    """The model's step is the exact arc of the (v, omega) it reports, up to the largest turn."""
    rng = np.random.default_rng(0)
    look = 7.5
    x, theta = rng.uniform(-50, 50, (40, 2)), rng.uniform(-np.pi, np.pi, 40)
    c = unicycles(40, 15.0, 3.0, look)
    u = rng.uniform(-15, 15, (40, 2))
    u[0] = 12.0 * heading_vector(theta[0])  # straight ahead: omega = 0 exactly
    u[1:3] = 12.0 * heading_vector(theta[1:3]) + [[1e-9, -2e-9], [-1e-7, 3e-8]]  # nearly so
    u[3] = 40.0 * heading_vector(theta[3] + np.pi / 2)  # sideways: the largest turn, clipped
    x_new, th_new, _, v, omega = move(c, x, theta, u)
    assert omega[0] == 0.0 and 0.0 < np.max(np.abs(omega[1:3])) < 1e-8
    assert abs(omega[3]) == 3.0
    x_ref, th_ref = euler(x, theta, v, omega, DT)
    np.testing.assert_allclose(x_new, x_ref, atol=1e-4)  # Euler's own error is O(h) = 1e-6
    wrapped = np.angle(np.exp(1j * (th_new - th_ref)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
    assert np.all(np.abs(th_new) <= np.pi)
    # a straight line at omega = 0 exactly
    np.testing.assert_allclose(x_new[0], x[0] + v[0] * DT * heading_vector(theta[0]), atol=1e-12)


def polygon_points(rng, count, heading, v_max, omega_max, look):
    """Random points of the input polygon (rejection sampling in its bounding box)."""
    G, b = polygon(unicycles(len(heading), v_max, omega_max, look), heading)
    side = b[..., 4]  # Y_max
    body = rng.uniform(-1, 1, (count, *heading.shape, 2)) * np.stack(
        [np.full_like(side, v_max), side], -1
    )
    c, s = np.cos(heading), np.sin(heading)
    pts = np.stack([c * body[..., 0] - s * body[..., 1], s * body[..., 0] + c * body[..., 1]], -1)
    inside = np.all(np.einsum("...rk,...k->...r", G, pts) <= b, axis=-1)
    return pts, inside


@pytest.mark.parametrize(("omega_max", "look"), [(3.0, 7.5), (1.0, 5.0), (6.0, 2.0), (3.0, 0.5)])
def test_the_model_realises_the_velocity_within_the_bounds(omega_max, look):
    """Every u in the input polygon maps to |v| <= v_max, |omega| <= omega_max, and the exact arc
    moves the look-ahead point by exactly dt u."""
    rng = np.random.default_rng(1)
    v_max = 15.0
    heading = rng.uniform(-np.pi, np.pi, (50,))
    pts, inside = polygon_points(rng, 60, heading, v_max, omega_max, look)
    u, theta = pts[inside], np.broadcast_to(heading, inside.shape)[inside]
    assert len(u) > 1000
    x = rng.uniform(0, 100, u.shape)
    x_new, th_new, u_mean, v, omega = move(unicycles(len(u), v_max, omega_max, look), x, theta, u)
    assert np.max(np.abs(v)) <= v_max * (1 + 1e-12)
    assert np.max(np.abs(omega)) <= omega_max * (1 + 1e-12)
    p_old = x + look * heading_vector(theta)
    p_new = x_new + look * heading_vector(th_new)
    np.testing.assert_allclose(p_new, p_old + DT * u, atol=1e-10)
    np.testing.assert_allclose(u_mean, u, atol=1e-9)
    # the bounds are nearly reached: the polygon is an inner approximation, not a tiny one
    assert np.max(np.abs(v)) > 0.95 * v_max and np.max(np.abs(omega)) > 0.9 * omega_max
    # full speed straight ahead is in the polygon and needs no turn
    straight = unicycles(len(heading), v_max, omega_max, look)
    *_, v0, w0 = move(straight, x[: len(heading)], heading, v_max * heading_vector(heading))
    np.testing.assert_allclose(v0, v_max, rtol=1e-12)
    np.testing.assert_allclose(w0, 0.0, atol=1e-12)


def test_polygon_holds_the_point_speed_disc():
    rng = np.random.default_rng(2)
    for omega_max, look in ((3.0, 7.5), (1.0, 5.0)):
        speed = float(point_speed(15.0, omega_max, look, DT))
        heading = rng.uniform(-np.pi, np.pi, 200)
        ang = rng.uniform(-np.pi, np.pi, 200)
        G, b = polygon(unicycles(200, 15.0, omega_max, look), heading)
        on_circle = speed * heading_vector(ang)
        assert np.all(np.einsum("nrk,nk->nr", G, on_circle) <= b + 1e-9)
        assert np.any(np.einsum("nrk,nk->nr", G, 1.01 * on_circle) > b)  # and no larger one
    assert point_speed(15.0, 1.0, 5.0, DT) < 5.0  # l omega_max < v_max: slower sideways


def unicycle_s1(headings=None, which=range(5), omega_max=3.0):
    """paper_s1 with the robots in ``which`` as unicycles."""
    s = load_scenario("paper_s1")
    heads = np.linspace(-3.0, 3.0, 5) if headings is None else headings
    robots = tuple(
        Robot(r.position, r.radius, r.v_max, "unicycle", float(heads[i]), omega_max)
        if i in which
        else r
        for i, r in enumerate(s.robots)
    )
    return dataclasses.replace(s, name="s1_uni", robots=robots)


def look_ahead_points(world, traj):
    return traj.x + world.lookahead[:, None] * heading_vector(traj.heading)


def test_mixed_team_meets_the_deadline_and_each_robot_follows_its_model():
    s = unicycle_s1(headings=[0.0, np.pi / 2, -2.0, 1.0, 3.0], which=(1, 2, 4))
    world = World.from_scenario(s)
    traj, summary = simulate(s)
    assert summary["tasks"][0]["satisfied"]
    assert summary["robot_collisions"] == 0
    si, uni = [0, 3], [1, 2, 4]
    # single integrators: x[k+1] = x[k] + dt u[k], heading constant, no unicycle inputs
    np.testing.assert_array_equal(traj.x[1:, si], traj.x[:-1, si] + DT * traj.u[:, si])
    assert np.all(traj.heading[:, si] == 0.0) and np.all(np.isnan(traj.u_unicycle[:, si]))
    # unicycles: the look-ahead point moves by dt u; the centre by the exact arc of (v, omega)
    p = look_ahead_points(world, traj)
    np.testing.assert_allclose(p[1:, uni], p[:-1, uni] + DT * traj.u[:, uni], atol=1e-9)
    v, w = traj.u_unicycle[:, uni, 0], traj.u_unicycle[:, uni, 1]
    x_arc, th_arc = euler(traj.x[:-1, uni], traj.heading[:-1, uni], v, w, DT, substeps=2000)
    np.testing.assert_allclose(traj.x[1:, uni], x_arc, atol=1e-4)
    wrapped = np.angle(np.exp(1j * (traj.heading[1:, uni] - th_arc)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
    assert np.max(np.abs(v)) <= 15.0 and np.max(np.abs(w)) <= 3.0
    assert np.max(np.abs(w)) > 1.0  # the robots did turn


@pytest.mark.parametrize("backend", ["exact", "off"])
def test_unicycle_inputs_within_bounds_at_every_step_under_random_references(backend):
    """Random (often infeasible) references: every step's (v, omega) is within its bounds, and
    with the filter on the filter's velocity is realised exactly (the clip is a no-op)."""
    s = unicycle_s1()
    world = World.from_scenario(s)
    rng = np.random.default_rng(3)
    state = initial_state(world, np.repeat(world.x0[None], 4, axis=0))
    for _ in range(150):
        u_ref = rng.normal(0, 25, (4, 5, 2))
        p_old = world.control_points(state.x, state.heading)
        new, out = step(world, state, u_ref, backend)
        v, w = out.u_unicycle[..., 0], out.u_unicycle[..., 1]
        assert np.all(np.abs(v) <= world.v_max) and np.all(np.abs(w) <= world.omega_max)
        p_new = world.control_points(new.x, new.heading)
        np.testing.assert_allclose(p_new, p_old + DT * out.u, atol=1e-9)
        if backend == "exact":
            assert np.all(out.status != FilterStatus.INVALID_INPUT)
            np.testing.assert_allclose(out.u, out.u_filter, atol=1e-7)
        state = new


def obstacle_chase(speed):
    """A robot waiting at the origin (it cannot make the task) while an obstacle drives at it."""
    return Scenario(
        name="chase",
        dt=DT,
        horizon=20.0,
        robots=(Robot((0.0, 0.0), 10.0, 15.0), Robot((0.0, 300.0), 10.0, 15.0)),
        tasks=(Task((0.0, 400.0), 40.0, 19.0),),
        obstacles=(Obstacle((-150.0, 0.0), 20.0, (speed, 0.0)),),
    )


def test_fast_obstacle_warning_names_the_obstacle():
    with pytest.warns(FastObstacleWarning, match=r"obstacles\[0\] moves at 15"):
        Scenario(
            name="w",
            robots=(Robot((0.0, 0.0), 10.0, 15.0),),
            tasks=(Task((0.0, 100.0), 20.0, 19.0),),
            obstacles=(Obstacle((-150.0, 0.0), 20.0, (15.0, 0.0)),),
        )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        obstacle_chase(14.9)
    # a unicycle escapes more slowly than v_max (its input polygon's inscribed radius)
    uni = Robot((0.0, 0.0), 10.0, 15.0, "unicycle", 0.0, 3.0)
    with pytest.warns(FastObstacleWarning, match=r"robots\[0\]"):
        Scenario(
            name="w",
            robots=(uni,),
            tasks=(Task((0.0, 100.0), 20.0, 19.0),),
            obstacles=(Obstacle((-150.0, 0.0), 20.0, (14.99, 0.0)),),
        )


@pytest.mark.parametrize("unicycle", [False, True])
def test_a_robot_outruns_a_slower_obstacle_but_not_a_faster_one(unicycle):
    for speed, safe in ((12.0, True), (30.0, False)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore" if not safe else "error", FastObstacleWarning)
            s = obstacle_chase(speed)
            s = families.as_unicycles(s, 0) if unicycle else s
        traj, summary = simulate(s)
        if safe:
            assert summary["obstacle_collisions"] == 0 and summary["min_obstacle_clearance"] >= 0
            assert summary["relaxed_by_kind"]["obstacle"] == 0
            assert np.linalg.norm(traj.x[-1, 0] - traj.x[0, 0]) > 50  # it really had to move
        else:
            assert summary["obstacle_collisions"] > 0
        np.testing.assert_allclose(traj.obstacles[:, 0, 0], -150.0 + speed * traj.t, atol=1e-9)


def test_observations_follow_the_moving_obstacle():
    s = obstacle_chase(12.0)
    world = World.from_scenario(s)
    cfg = ObservationConfig()
    env = BatchedEnv(s, 1, observation=cfg)
    policy, tr = CBFBaseline(env), env.reset()
    for _ in range(60):
        tr = env.step(policy(tr.obs, tr.info))
    state, obs = tr.state, tr.obs
    _, scale = world_frame(world)
    centre = world.obstacle_centers(state.t)[0, 0]
    assert centre[0] == pytest.approx(-150.0 + 12.0 * 3.0)
    slot = obs[0, 0, ObservationLayout.of(world, cfg).slices["obstacles"]]
    np.testing.assert_allclose(slot[:2], (centre - state.x[0, 0]) / scale, atol=1e-6)
    assert slot[3] == 1.0  # present


def test_random_starts_keep_look_ahead_discs_apart():
    s = load_scenario("paper_s1_unicycle")
    world = World.from_scenario(s)
    rng = np.random.default_rng(4)
    reach = world.radius + world.lookahead
    for _ in range(30):
        x = random_start(world, rng, 60.0)
        p = world.control_points(x[None], world.heading0[None])[0]
        gap = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(5) * 1e9
        assert np.all(gap >= reach[:, None] + reach[None])


def filtered_clearance(world, traj):
    """Smallest gap of the filtered discs (radius + l about p) to obstacles and teammates."""
    gaps = world.clearances(traj.x, traj.t, traj.heading)
    return min(float(np.min(g)) for g in gaps if g.size)


def obstacle_barrier(world, traj):
    """The obstacle entry's h (fused/barriers.py) at every recorded step ``(T+1, N, K)``, each
    step standing in for a copy; the sensing range left out, so that every pair has its row."""
    (entry,) = (kind for kind in BARRIERS if kind.code == RowKind.OBSTACLE)
    c = SimpleNamespace(
        radius=world.radius,
        reach=world.radius + world.lookahead,
        obstacle_radius=world.obstacle_radius,
        obstacle_velocity=world.obstacle_velocity,
        sense=np.inf,
    )
    p, s = look_ahead_points(world, traj), SimpleNamespace(x=traj.x, v=np.zeros_like(traj.x))
    h = np.empty((*traj.x.shape[:2], len(world.obstacle_radius)))
    for e, i, q in np.ndindex(h.shape):
        ctx = SimpleNamespace(p=p[e], obs=traj.obstacles[e])
        ok, h[e, i, q], *_ = entry.jet(c, s, e, i, q, ctx)
        assert ok
    return h


def test_filtered_clearance_is_the_barrier():
    """The gaps world.clearances reports for the filtered discs match the obstacle barrier."""
    s = load_scenario("crossing")
    s = families.as_unicycles(s, 1)
    world = World.from_scenario(s)
    traj, _ = simulate(dataclasses.replace(s, horizon=3.0))
    h = obstacle_barrier(world, traj)
    _, gap = world.clearances(traj.x, traj.t, traj.heading)
    reach = (world.radius + world.lookahead)[:, None] + world.obstacle_radius
    np.testing.assert_allclose((gap + reach) ** 2 - reach**2, h, rtol=1e-9)
    body = world.clearances(traj.x, traj.t)[1]
    assert np.all(body >= gap - 1e-9)  # the filtered disc contains the body


@pytest.mark.parametrize("name", ["crossing", "paper_s1_unicycle"])
def test_new_builtins_meet_their_deadlines_without_contact(name):
    s = load_scenario(name)
    traj, summary = simulate(s)
    assert all(t["satisfied"] and not t["missed"] for t in summary["tasks"])
    assert summary["robot_collisions"] == 0 and summary["obstacle_collisions"] == 0
    assert summary["relaxed_by_kind"]["obstacle"] == 0 and summary["relaxed_by_kind"]["robot"] == 0
    assert filtered_clearance(World.from_scenario(s), traj) >= -1e-9
    assert traj.obstacles.shape == (len(traj.t), len(s.obstacles), 2)
    assert traj.heading.shape == traj.x.shape[:2] and traj.u_unicycle.shape == traj.u.shape


@pytest.mark.slow
@pytest.mark.parametrize("unicycle", [False, True])
def test_crossing_family_never_penetrates(unicycle):
    """Obstacles slower than the robots: no penetration, no overlap (docs/dynamics.md)."""
    for seed in range(12):
        s = families.crossing_paths(seed)
        s = families.as_unicycles(s, seed) if unicycle else s
        assert all(o.speed < 15.0 for o in s.obstacles)
        traj, summary = simulate(s)
        assert summary["obstacle_collisions"] == 0 and summary["robot_collisions"] == 0
        assert summary["relaxed_by_kind"]["obstacle"] == 0, seed
        # the filtered discs themselves stay clear: the barrier holds exactly in discrete time
        assert filtered_clearance(World.from_scenario(s), traj) >= -1e-6, seed


@pytest.mark.slow
def test_unicycle_family_never_overlaps():
    for seed in range(12):
        s = families.as_unicycles(families.unblocked(seed), seed)
        _, summary = simulate(s)
        assert summary["obstacle_collisions"] == 0 and summary["robot_collisions"] == 0, seed


def test_families_are_seeded_and_what_they_claim():
    for seed in range(10):
        a, b = families.crossing_paths(seed), families.crossing_paths(seed)
        assert a == b
        still = families.crossing_paths(seed, moving=False)
        assert [o.center for o in still.obstacles] == [o.center for o in a.obstacles]
        assert all(o.speed == 0.0 for o in still.obstacles)
        assert all(3.0 <= o.speed <= 9.0 for o in a.obstacles) and a.obstacles
        uni = families.as_unicycles(a, seed)
        assert all(r.is_unicycle for r in uni.robots)
        assert [r.position for r in uni.robots] == [r.position for r in a.robots]
