"""Walls (docs/model.md §9.6) and the lidar observation (docs/model.md §9.7)."""

import argparse
import math
from dataclasses import replace

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import splitcbf_env
from splitcbf_env import BatchedEnv, load_scenario
from splitcbf_env.config import (
    Robot,
    Scenario,
    ScenarioError,
    Task,
    Wall,
    scenario_from_dict,
    scenario_to_toml,
)
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.starts import random_start
from splitcbf_env.core.world import World, initial_state
from splitcbf_env.errors import UsageError
from splitcbf_env.filter import SafetyFilter
from splitcbf_env.fused.barriers import BARRIERS, context
from splitcbf_env.fused.layout import pack, to_state
from splitcbf_env.fused.lidar import ray_disc, ray_segment
from splitcbf_env.fused.walls import Walls, closest
from splitcbf_env.safety.problem import RowKind
from splitcbf_env.simulate import simulate
from splitcbf_env.training.search_options import NO_SEARCH, Search, add_search_args


def _scenario(x=(0.0, 0.0), walls=((50.0, -100.0), (50.0, 100.0)), deadline=30.0, **kw) -> Scenario:
    """One robot (radius 10) at ``x``, a task behind a vertical wall at x = 50."""
    kw.setdefault("horizon", 10.0)
    return Scenario(
        "wall",
        robots=(Robot(x, radius=10.0, v_max=15.0),),
        tasks=(Task((150.0, 0.0), 20.0, deadline),),
        walls=(Wall(*walls),),
        **kw,
    )


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"start": [0.0, 0.0], "end": [0.0, 0.0]}, r"walls\[0\]\.end must differ from start"),
        ({"start": [0.0, 0.0], "end": [1.0, math.inf]}, r"walls\[0\]\.end\[1\] must be finite"),
        ({"start": [0.0, 2e6], "end": [1.0, 0.0]}, r"walls\[0\]\.start\[1\] must be in"),
        ({"start": [0.0, 0.0], "end": 3.0}, r"walls\[0\]\.end must be a pair"),
        ({"start": [0.0, 0.0]}, r"walls\[0\]: missing required field 'end'"),
        ({"start": [0.0, 0.0], "end": [1.0, 0.0], "width": 1}, "unknown key 'width'"),
    ],
)
def test_bad_walls_are_one_line_scenario_errors(table, message):
    data = {
        "name": "w",
        "robots": [{"position": [-100.0, 0.0]}],
        "tasks": [{"center": [100.0, 0.0], "radius": 10.0, "deadline": 20.0}],
        "walls": [table],
    }
    with pytest.raises(ScenarioError, match=message) as err:
        scenario_from_dict(data)
    assert "\n" not in str(err.value)


def test_a_robot_starting_on_a_wall_is_refused():
    with pytest.raises(ScenarioError, match=r"robots\[0\] overlaps walls\[0\] at the start"):
        _scenario(x=(41.0, 0.0))
    assert _scenario(x=(40.0, 0.0)).walls[0].end == (50.0, 100.0)  # touching is allowed


def test_walls_round_trip_through_toml(tmp_path):
    s = load_scenario("corridor")
    path = tmp_path / "c.toml"
    path.write_text(scenario_to_toml(s))
    assert load_scenario(path) == s and len(s.walls) == 4


def test_closest_point_and_the_wall_barrier():
    assert closest(0.0, 5.0, -1.0, 0.0, 1.0, 0.0) == (0.0, 0.0)
    assert closest(4.0, 3.0, -1.0, 0.0, 1.0, 0.0) == (1.0, 0.0)  # past the end: the end
    world = World.from_scenario(_scenario(x=(20.0, 30.0)))
    c = pack(world, velocity_mode=True, observation=ObservationConfig(), reward=RewardConfig())
    s = to_state(initial_state(world, world.x0[None]))
    walls = next(entry for entry in BARRIERS if isinstance(entry, Walls))
    ok, h, gx, gy, h_t, _d1, _d2, share, weight, level, index = walls.jet(
        c, s, 0, 0, 0, context(c, s, 0)
    )
    assert ok and (h, gx, gy, h_t) == (30.0**2 - 10.0**2, -60.0, 0.0, 0.0)
    assert (share, weight, level, index) == (1.0, 1.0, RowKind.OBSTACLE.level, 0)
    far = World.from_scenario(_scenario(x=(-60.0, 0.0)))  # 110 from the wall, sensing 100
    s = to_state(initial_state(far, far.x0[None]))
    assert walls.candidates(c, s, 0, 0, None) == 1
    assert not walls.jet(c, s, 0, 0, 0, context(c, s, 0))[0]


def test_a_robot_driven_at_a_wall_stops_before_it():
    """The task lies straight behind the wall: the filter holds the robot off it (its wall row
    binding, never relaxed), and the kernels' clearances are the world's gaps to the wall."""
    s = _scenario(walls=((50.0, -300.0), (50.0, 300.0)), deadline=9.5)
    traj, summary = simulate(s)
    gaps = World.from_scenario(s).clearances(traj.x, traj.t)[1]
    assert summary["obstacle_collisions"] == 0 and summary["relaxed_by_kind"]["wall"] == 0
    assert 0.0 <= summary["min_obstacle_clearance"] < 10.0  # from 40: it pressed on the wall
    assert summary["min_obstacle_clearance"] == pytest.approx(gaps.min(), abs=1e-12)
    assert traj.x[:, 0, 0].max() <= 40.0 + 1e-9


def test_the_filter_refuses_positions_inside_a_wall():
    filt = SafetyFilter(_scenario())
    with pytest.raises(UsageError, match="robot 0 is inside wall 0"):
        filt.reset(positions=np.array([[45.0, 0.0]]))


def test_randomized_starts_never_touch_a_wall():
    world = World.from_scenario(_scenario(x=(30.0, 0.0)))
    rng = np.random.default_rng(0)
    starts = np.stack([random_start(world, rng, 40.0) for _ in range(200)])
    assert np.all(world.wall_gaps(starts, world.radius) > 0.0)
    assert np.any(starts[:, 0, 0] > 30.0)


def test_ray_hits_match_hand_computed_geometry():
    r2 = math.sqrt(0.5)
    assert ray_segment(0.0, 0.0, 1.0, 0.0, 5.0, -1.0, 5.0, 1.0) == 5.0
    assert ray_segment(0.0, 0.0, r2, r2, 5.0, -10.0, 5.0, 10.0) == pytest.approx(5.0 * math.sqrt(2))
    assert ray_segment(0.0, 0.0, -1.0, 0.0, 5.0, -1.0, 5.0, 1.0) == math.inf  # behind
    assert ray_segment(0.0, 0.0, 1.0, 0.0, 5.0, 1.0, 5.0, 3.0) == math.inf  # beside
    assert ray_segment(0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 8.0, 0.0) == 3.0  # along the ray
    assert ray_disc(0.0, 0.0, 1.0, 0.0, 10.0, 0.0, 2.0) == 8.0
    assert ray_disc(0.0, 0.0, 1.0, 0.0, 10.0, 3.0, 2.0) == math.inf
    assert ray_disc(0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 2.0) == 0.0  # from inside
    assert ray_disc(0.0, 0.0, 1.0, 0.0, 10.0, 1.0, 2.0) == pytest.approx(10.0 - math.sqrt(3.0))


def test_lidar_rays_read_walls_obstacles_and_robots():
    """Four rays over 2 pi about +x: at -135, -45, 45 and 135 degrees."""
    s = replace(
        _scenario(walls=((50.0, -100.0), (50.0, 100.0))),
        robots=(Robot((0.0, 0.0), 10.0), Robot((-40.0, 40.0), 10.0 * math.sqrt(2))),
    )
    s = replace(s, obstacles=(splitcbf_env.config.Obstacle((-30.0, -30.0), 5.0),))
    cfg = ObservationConfig(lidar_rays=4, lidar_range=100.0)
    env = BatchedEnv(s, 1, observation=cfg)
    rays = env.layout.field(env.reset(seed=0).obs, "rays", "range")[0]
    d = 30.0 * math.sqrt(2)
    want = [(d - 5.0) / 100, 50 * math.sqrt(2) / 100, 50 * math.sqrt(2) / 100, d / 100]
    np.testing.assert_allclose(rays[0], want, atol=1e-6)
    assert env.layout.slices["rays"].stop == env.layout.slices["uncovered"].start
    plain = BatchedEnv(s, 1)
    assert env.obs_dim == plain.obs_dim + 4


def test_lidar_observations_pass_the_pettingzoo_checks_and_stay_in_bounds():
    cfg = ObservationConfig(teammates=0, obstacles=0, lidar_rays=16, lidar_range=80.0)
    env = splitcbf_env.parallel_env("corridor", observation=cfg)
    parallel_api_test(env, num_cycles=100)
    obs, _ = env.reset(seed=3)
    space = env.observation_space(env.agents[0])
    for _ in range(50):
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        for o in obs.values():
            assert space.contains(o)
    rays = BatchedEnv("corridor", 1, observation=cfg)
    got = rays.layout.field(rays.reset(seed=0).obs, "rays", "range")
    assert got.shape == (1, 3, 16) and np.all((got >= 0.0) & (got <= 1.0)) and np.any(got < 1.0)


def test_bad_lidar_options_are_refused():
    with pytest.raises(ValueError, match="lidar_rays must be an int >= 0"):
        ObservationConfig(lidar_rays=-1)
    with pytest.raises(ValueError, match="lidar_fov must be in"):
        ObservationConfig(lidar_fov=7.0)


def test_lidar_flags_reach_the_env_options(capsys):
    p = argparse.ArgumentParser()
    add_search_args(p)
    args = p.parse_args(["--lidar-rays", "8", "--lidar-range", "50", "--lidar-fov", "3"])
    search = Search.of(args)
    want = ObservationConfig(lidar_rays=8, lidar_range=50.0, lidar_fov=3.0)
    assert search.env_options()["observation"] == want
    assert Search.of(search.config()) == search and Search.of({}) == NO_SEARCH
    with pytest.raises(SystemExit):
        p.parse_args(["--lidar-range", "0"])
    assert "lidar_range must be in (0, 1e+06], got 0.0" in capsys.readouterr().err


def test_unicycles_keep_their_look_ahead_discs_off_the_walls():
    """Walls filter a unicycle at its look-ahead point with radius + l (docs/model.md §9.4)."""
    s = load_scenario("corridor")
    robots = tuple(replace(r, dynamics="unicycle", omega_max=3.0) for r in s.robots)
    s = replace(s, robots=robots)
    traj, summary = simulate(s)
    world = World.from_scenario(s)
    p = world.control_points(traj.x, traj.heading)
    assert np.all(world.wall_gaps(p, world.radius + world.lookahead) >= 0.0)
    assert summary["obstacle_collisions"] == 0 and summary["relaxed_by_kind"]["wall"] == 0
