"""Robot failures (docs/model.md §9.1): frozen robots, dropped shares, hard rows, random times."""

import json
from dataclasses import replace

import numpy as np
import pytest
from stepping import fused, step
from test_families import family_run

from splitcbf_env import SafetyFilter, families
from splitcbf_env.cli import main
from splitcbf_env.config import Failure, Robot, Scenario, Task, load_scenario
from splitcbf_env.core.failures import draw_failure_times
from splitcbf_env.core.world import World, early_warning, initial_state
from splitcbf_env.safety.problem import RowKind
from splitcbf_env.simulate import simulate


@pytest.fixture(scope="module")
def failure_run():
    return simulate(load_scenario("failure"))


def pending_steps(traj, summary, m=0):
    at = summary["tasks"][m]["satisfied_at"]
    return traj.t < (np.inf if at is None else at - 1e-9)


def test_failed_robot_stops_and_drops_its_share(failure_run):
    traj, summary = failure_run
    s = load_scenario("failure")
    k = int(np.searchsorted(traj.t, 5.0 - 1e-12))  # first step with t >= at
    np.testing.assert_array_equal(traj.failed[:, 1], traj.t >= 5.0)
    assert not traj.failed[:, [0, 2, 3, 4]].any()
    assert np.any(traj.u[k - 1, 1] != 0.0)  # it was moving up to the failure
    assert np.all(traj.u[k:, 1] == 0.0)  # exactly zero from the failure step on
    assert np.all(traj.x[k:, 1] == traj.x[k, 1])
    np.testing.assert_array_equal(traj.x[1:], traj.x[:-1] + s.dt * traj.u)
    assert traj.alpha[k - 1, 0, 1] == traj.alpha[k - 1, 0].max()  # it held the largest share
    assert np.all(traj.alpha[k:, 0, 1] == 0.0)
    live = pending_steps(traj, summary)
    serving = (traj.h[:, 0] >= 0.0) & ~traj.failed
    np.testing.assert_allclose(
        np.where(serving, traj.alpha[:, 0], 0.0)[live].sum(-1), 1.0, atol=1e-9
    )
    assert np.all(traj.alpha[:, 0][~serving] == 0.0)
    assert np.all((traj.alpha >= 0.0) & (traj.alpha <= 1.0))
    task = summary["tasks"][0]
    assert task["satisfied"] and task["satisfied_by"] != 1
    assert (
        summary["robots"] == [{"failed_at": None}, {"failed_at": 5.0}] + [{"failed_at": None}] * 3
    )
    assert summary["robot_collisions"] == 0


def test_failed_robot_has_no_rows_and_others_take_the_full_row():
    s = Scenario(
        name="pair",
        robots=(Robot((0.0, 0.0)), Robot((40.0, 0.0))),
        tasks=(Task((200.0, 0.0), 20.0, 30.0),),
        failures=(Failure(1, 0.0),),
    )
    world = World.from_scenario(s)
    state = initial_state(world, world.x0[None])
    assert state.failed.tolist() == [[False, True]]
    np.testing.assert_allclose(state.alpha[0, 0], [1.0, 0.0])  # eq. 11 over the live robot
    rows = fused(world, "exact").filter
    p = rows(state, np.zeros((1, 2, 2)), full=True).problem
    assert not p.valid[1].any()
    row = np.flatnonzero(p.valid[0] & (p.kind[0] == RowKind.ROBOT))
    live = replace(state, failed=np.zeros_like(state.failed))
    p_live = rows(live, np.zeros((1, 2, 2)), full=True).problem
    row_live = np.flatnonzero(p_live.valid[0] & (p_live.kind[0] == RowKind.ROBOT))
    assert row.size == row_live.size == 1
    np.testing.assert_allclose(p.b[0, row], 2.0 * p_live.b[0, row_live])  # kappa(h), not half


def ram_world():
    return World.from_scenario(
        Scenario(
            name="ram",
            robots=(Robot((0.0, 0.0)), Robot((60.0, 1.0)), Robot((60.0, 80.0))),
            tasks=(Task((300.0, 0.0), 20.0, 30.0),),
            failures=(Failure(1, 0.3),),
            horizon=10.0,
        )
    )


def ram(world, state):
    """Robot 0 at full speed at robot 1; robots 1 and 2 asked to move too."""
    aim = state.x[0, 1] - state.x[0, 0]
    u_ref = np.zeros((1, 3, 2))
    u_ref[0, 0] = 15.0 * aim / np.linalg.norm(aim)
    u_ref[0, 1:] = [[-15.0, 0.0], [0.0, -15.0]]  # ignored once robot 1 has failed
    return u_ref


def test_no_one_can_push_into_a_failed_robot():
    """A robot driven at full speed at a failed one stops at its surface; the failed one stays."""
    world = ram_world()
    state = initial_state(world, world.x0[None])
    frozen = []
    for _ in range(120):
        state, out = step(world, state, ram(world, state))
        gap = np.linalg.norm(state.x[0, 0] - state.x[0, 1]) - 30.0
        assert gap >= -1e-9
        if state.failed[0, 1]:
            frozen.append(state.x[0, 1])
    assert len(frozen) == 120 - 5 and np.all(np.array(frozen) == frozen[0])
    assert gap < 1.0  # it really pressed against the failed robot
    assert np.all(out.u[0, 1] == 0.0) and out.status[0, 1] == 0


def test_failed_robot_stands_still_with_the_qpsolvers_backend():
    world = ram_world()
    state = initial_state(world, world.x0[None])
    for k in range(12):
        state, out = step(world, state, ram(world, state), backend="qpsolvers")
        assert np.all(out.u[0, 1] == 0.0) == (k >= 6)


def test_failed_robot_never_satisfies_a_task():
    s = Scenario(
        name="edge",
        robots=(Robot((0.0, 0.0)), Robot((0.0, 200.0))),
        tasks=(Task((40.0, 0.0), 20.0, 30.0),),
        failures=(Failure(0, 0.05),),
    )
    inside = np.array([[35.0, 0.0], [0.0, 200.0]])
    for scenario, fails in ((s, True), (replace(s, failures=()), False)):
        f = SafetyFilter(scenario)
        f.reset()
        new = f(inside, np.zeros((2, 2)), 0.05).state
        assert new.failed[0, 0] == fails and new.satisfied[0, 0] == (not fails)
        assert new.satisfied_by[0, 0] == (-1 if fails else 0)


def test_early_warning_ignores_failed_robots():
    pending = np.array([[True]])
    h = np.array([[[2.0, -1.0]]])
    assert not early_warning(pending, h)[0, 0]
    assert early_warning(pending, h, np.array([[True, False]]))[0, 0]


def test_all_failed_gives_early_warning_and_no_share():
    s = replace(load_scenario("failure"), failures=tuple(Failure(i, 1.0) for i in range(5)))
    traj, summary = simulate(s)
    assert np.all(traj.alpha[traj.t >= 1.0] == 0.0)
    assert summary["tasks"][0]["warning_at"] == 1.0 and summary["tasks"][0]["missed"]
    assert np.all(traj.u[20:] == 0.0)


@pytest.mark.parametrize("seed", [2, 3, 5, 7])
def test_handover_after_failure(seed):
    """Seeds where a trailing robot is blocked by the failed one: robot 1 takes over."""
    s = families.failure(seed)
    traj, summary = family_run(families.failure, seed, "handover")
    k = int(np.argmax(traj.failed[:, 0]))
    assert len(s.robots) >= 3 and traj.alpha[k - 1, 0].argmax() == 0
    trailing = np.linalg.norm(traj.x[k:, 2] - traj.x[k:, 0], axis=-1) - 20.0
    assert trailing.min() < 10.0  # the failed robot is in the trailing robot's way
    assert trailing.min() >= 0.0
    task = summary["tasks"][0]
    assert task["satisfied"] and task["satisfied_by"] == 1
    assert summary["robot_collisions"] == 0 and summary["obstacle_collisions"] == 0


def test_failure_family_meets_deadlines():
    met, collisions = 0, 0
    for seed in range(20):
        _, summary = family_run(families.failure, seed, "handover")
        met += all(t["satisfied"] for t in summary["tasks"])
        collisions += summary["robot_collisions"] + summary["obstacle_collisions"]
    assert met >= 18 and collisions == 0


def test_failure_family_is_what_it_claims():
    for seed in range(50):
        s = families.failure(seed)
        task = s.tasks[0]
        spare = [
            task.deadline
            - (np.linalg.norm(np.subtract(r.position, task.center)) - task.radius) / 15
            for r in s.robots
        ]
        assert int(np.argmax(spare)) == 0 and s.failures[0].robot == 0
        assert 6.0 <= spare[1] <= 9.0
        assert 1.0 <= s.failures[0].at <= spare[1] - 0.6 + 0.005


def test_random_failure_times_are_seeded():
    a = draw_failure_times(np.random.default_rng(7), 5, 0.1, 20.0)
    b = draw_failure_times(np.random.default_rng(7), 5, 0.1, 20.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, draw_failure_times(np.random.default_rng(8), 5, 0.1, 20.0))
    assert np.all((a <= 20.0) | np.isinf(a)) and np.all(a >= 0.0)
    many = draw_failure_times(np.random.default_rng(0), 20000, 0.05, np.inf)
    assert abs(np.mean(many) - 20.0) < 0.5  # exponential with mean 1 / rate
    cut = draw_failure_times(np.random.default_rng(0), 20000, 0.05, 10.0)
    assert abs(np.mean(np.isfinite(cut)) - (1 - np.exp(-0.5))) < 0.02
    rng = np.random.default_rng(3)
    assert np.all(np.isinf(draw_failure_times(rng, 4, 0.0, 20.0)))
    assert rng.random() == np.random.default_rng(3).random()  # rate 0 draws nothing


@pytest.mark.parametrize("rate", [-0.1, np.nan, np.inf, "1"])
def test_bad_failure_rate_is_named(rate):
    with pytest.raises(ValueError, match="failure_rate"):
        draw_failure_times(np.random.default_rng(0), 3, rate, 10.0)


def test_random_failures_in_a_batch_match_single_runs():
    """Per-env failure times through one mechanism: a batch of 3 equals three single runs."""
    world = World.from_scenario(load_scenario("paper_s2"))
    times = np.stack(
        [draw_failure_times(np.random.default_rng(s), world.n_robots, 0.15, 20.0) for s in range(3)]
    )
    times = np.minimum(times, world.fail_at)
    assert np.isfinite(times).any() and np.isinf(times).any()

    def run(fail_at):
        x0 = np.broadcast_to(world.x0, (len(fail_at), 5, 2))
        state = initial_state(world, x0, fail_at=fail_at)
        xs, failed = [], []
        for _ in range(200):
            state, _ = step(world, state, np.zeros((len(fail_at), 5, 2)))
            xs.append(state.x)
            failed.append(state.failed)
        return np.array(xs), np.array(failed)

    x_batch, failed_batch = run(times)
    for e in range(3):
        x_one, failed_one = run(times[e : e + 1])
        np.testing.assert_allclose(x_batch[:, e], x_one[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(failed_batch[:, e], failed_one[:, 0])
        t = world.dt * np.arange(1, 201)
        np.testing.assert_array_equal(failed_one[:, 0], t[:, None] >= times[e])


def test_cli_fail_flag_writes_failures(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["simulate", "--scenario", "paper_s1", "--quiet", "--out", str(out)]
    assert main([*args, "--fail", "1@5", "--fail", "3@7.5"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [r["failed_at"] for r in summary["robots"]] == [None, 5.0, None, 7.5, None]
    assert summary["tasks"][0]["satisfied"] and summary["tasks"][0]["satisfied_by"] not in (1, 3)
    data = np.load(out / "trajectory.npz")
    assert data["failed"].shape == (401, 5) and data["failed"].dtype == bool
    assert data["failed"][:, 3].sum() == 401 - 150
    capsys.readouterr()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--fail", "x"], "--fail: expected ROBOT@TIME"),
        (["--fail", "9@3"], "--fail: failures[0].robot: unknown robot index 9"),
        (["--fail", "1@-2"], "--fail 1@-2: at must be >= 0"),
        (["--fail", "1@abc"], "--fail 1@abc: expected a number"),
        (["--fail", "1@3", "--fail", "1@4"], "--fail: failures[1].robot: robot 1 already fails"),
        (["--comm-range", "0"], "--comm-range: range must be > 0"),
        (["--comm-range", "far"], "--comm-range: expected a number"),
        (["--dropout", "1"], "--dropout: dropout must be < 1"),
        (["--dropout", "-0.5"], "--dropout: dropout must be >= 0"),
    ],
)
def test_cli_bad_flags_exit_2_with_one_line(tmp_path, capsys, flags, message):
    args = ["simulate", "--scenario", "paper_s1", "--quiet", "--out", str(tmp_path / "o")]
    assert main([*args, *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err
    assert not (tmp_path / "o").exists()


def test_pettingzoo_agent_of_a_failed_robot_terminates_once_then_leaves():
    import splitcbf_env

    env = splitcbf_env.parallel_env("failure", action_mode="velocity")
    obs, infos = env.reset(seed=0)
    assert not infos["robot_1"]["failed"]
    seen = []
    while env.agents:
        obs, _, term, _, infos = env.step({a: np.zeros(2) for a in env.agents})
        seen.append(dict(term))
        if "robot_1" not in env.agents:
            break
    assert seen[-1]["robot_1"] and infos["robot_1"]["failed"]
    assert not any(step.get("robot_1") for step in seen[:-1])
    assert env.world_state.t[0] == pytest.approx(5.0)  # the first step with t >= 5
    obs, _, term, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert "robot_1" not in obs and "robot_1" not in term and "robot_1" not in infos
    with pytest.raises(ValueError, match="unknown agent 'robot_9'"):
        env.step({**dict.fromkeys(env.agents, np.zeros(2)), "robot_9": np.zeros(2)})


def test_actions_for_agents_that_left_are_ignored():
    """TorchRL and BenchMARL send an action for every agent of a group, failed ones included."""
    import splitcbf_env

    envs = [splitcbf_env.parallel_env("failure", failure_rate=0.05) for _ in range(2)]
    for env in envs:
        env.reset(seed=1)
    while envs[0].agents:
        live = {a: np.full(2, 0.5) for a in envs[0].agents}
        every = {a: np.full(2, -1.0) for a in envs[1].possible_agents} | live
        a, b = envs[0].step(live), envs[1].step(every)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_equal(x, y)
        assert envs[0].agents == envs[1].agents
    assert envs[0].world_state.failed[0].sum() >= 2  # robot_1 and a random one


def test_aec_env_runs_through_failures():
    import splitcbf_env

    env = splitcbf_env.env("failure", failure_rate=0.05, max_cycles=150)
    env.reset(seed=1)
    ended = set()
    for agent in env.agent_iter():
        _, _, term, trunc, _ = env.last()
        if term or trunc:
            ended.add(agent)
        env.step(None if term or trunc else np.full(2, 0.5, np.float32))
    assert ended == set(env.possible_agents)
    assert env.unwrapped.world_state.failed[0].sum() >= 2


@pytest.mark.parametrize("mode", ["coverage", "velocity"])
def test_pettingzoo_checkers_pass_with_failures(mode):
    import types

    from pettingzoo.test import (
        api_test,
        max_cycles_test,
        parallel_api_test,
        parallel_seed_test,
        seed_test,
    )
    from pettingzoo.utils import parallel_to_aec

    import splitcbf_env

    def make(**kw):
        return splitcbf_env.parallel_env("failure", action_mode=mode, failure_rate=0.05, **kw)

    parallel_api_test(make(), num_cycles=300)
    api_test(parallel_to_aec(make()), num_cycles=300)
    seed_test(lambda: parallel_to_aec(make()), num_cycles=200)
    parallel_seed_test(make, num_cycles=50)
    max_cycles_test(
        types.SimpleNamespace(parallel_env=make, env=lambda **kw: parallel_to_aec(make(**kw)))
    )


def test_random_failures_are_seeded_and_frozen():
    from splitcbf_env import BatchedEnv

    def run(seed):
        env = BatchedEnv("paper_s1", 4, action_mode="velocity", failure_rate=0.1)
        env.reset(seed=seed)
        first = env.state.fail_at.copy()
        xs = []
        for _ in range(100):
            tr = env.step(np.full((4, 5, 2), 0.5))
            xs.append(tr.state.x)
        return first, np.stack(xs), tr

    a, xa, tr = run(3)
    b, xb, _ = run(3)
    c, _, _ = run(4)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(xa, xb)
    assert not np.array_equal(a, c) and np.isfinite(a).any()
    failed = tr.info["failed"]
    assert failed.any() and np.array_equal(failed, tr.state.failed)
    k = np.argwhere(tr.state.failed)
    for e, i in k:
        t_fail = tr.state.fail_at[e, i]
        step = int(np.ceil(t_fail / 0.05 - 1e-9))  # first step with t >= fail_at
        frozen = xa[step - 1 :, e, i]
        assert np.all(frozen == frozen[0])  # never moves again
    np.testing.assert_array_equal(tr.info["u_safe"][failed], 0.0)


def test_sb3_trains_with_random_failures():
    pytest.importorskip("stable_baselines3")
    import torch
    from stable_baselines3 import PPO

    import splitcbf_env

    torch.set_num_threads(1)
    vec = splitcbf_env.make_vec_env("search", 4, failure_rate=0.05, randomize=10.0)
    model = PPO("MlpPolicy", vec, seed=0, n_steps=64, batch_size=256, n_epochs=1, device="cpu")
    model.learn(2048)
    assert model.num_timesteps >= 2048
    failed = vec.last.info["failed"]
    assert failed.shape == (4, 4)
