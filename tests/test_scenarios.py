"""The paper's scenarios and multi_task through the simulator: outcomes, invariants, determinism."""

import json

import numpy as np
import pytest

from splitcbf_env.cli import main
from splitcbf_env.config import load_scenario, scenario_from_dict, scenario_to_toml
from splitcbf_env.safety.qp_backend import POLYGON_ERROR
from splitcbf_env.simulate import simulate


@pytest.fixture(scope="module")
def runs():
    return {name: simulate(load_scenario(name)) for name in ("paper_s1", "paper_s2", "multi_task")}


def steps_until_satisfied(traj, summary, m=0):
    at = summary["tasks"][m]["satisfied_at"]
    return int(np.searchsorted(traj.t, at - 1e-9))


def test_paper_s1_meets_the_deadline_with_margin(runs):
    traj, summary = runs["paper_s1"]
    s = load_scenario("paper_s1")
    task = summary["tasks"][0]
    assert task["satisfied"] and not task["missed"]
    assert task["satisfied_at"] <= s.tasks[0].deadline - s.deadline_margin
    np.testing.assert_allclose(traj.alpha[0, 0], [0.060, 0.274, 0.260, 0.210, 0.196], atol=5e-4)
    k = steps_until_satisfied(traj, summary)
    np.testing.assert_allclose(traj.alpha[:k].sum(-1), 1.0, atol=1e-9)
    assert np.all((traj.alpha >= 0) & (traj.alpha <= 1))
    assert summary["robot_collisions"] == 0


def test_paper_s1_barrier_of_responsible_robots_stays_non_negative(runs):
    traj, summary = runs["paper_s1"]
    k = steps_until_satisfied(traj, summary)
    holding = traj.alpha[:k] > 0
    assert np.all(traj.h[:k][holding] >= -1e-9)


def test_paper_s2_hands_over_without_penetration(runs):
    traj, summary = runs["paper_s2"]
    s = load_scenario("paper_s2")
    obstacle = np.array(s.obstacles[0].center)
    gap = np.linalg.norm(traj.x - obstacle, axis=-1) - s.obstacles[0].radius - 15.0
    assert np.min(gap) >= 0.0
    assert summary["obstacle_collisions"] == 0 and summary["robot_collisions"] == 0
    task = summary["tasks"][0]
    assert task["satisfied"] and task["satisfied_at"] < s.tasks[0].deadline
    blocked = int(np.argmax(traj.alpha[0, 0]))
    assert blocked == 1  # the largest initial share
    k = steps_until_satisfied(traj, summary)
    peak = int(np.argmax(traj.alpha[:k, 0, blocked]))
    assert traj.alpha[k - 1, 0, blocked] < traj.alpha[peak, 0, blocked] - 0.5  # it falls
    taker = task["satisfied_by"]
    assert taker != blocked
    assert traj.alpha[k - 1, 0, taker] > traj.alpha[0, 0, taker] + 0.5  # another rises
    np.testing.assert_allclose(traj.alpha[:k].sum(-1), 1.0, atol=1e-9)


def test_paper_protocol_on_s2_is_reported(runs):
    """The paper's protocol as written: rich-get-richer keeps the blocked robot in charge."""
    from dataclasses import replace

    s = load_scenario("paper_s2")
    s = replace(s, controller=replace(s.controller, protocol="paper"))
    traj, _ = simulate(s)
    assert traj.alpha[0, 0].argmax() == 1
    assert np.max(traj.alpha[:, 0, 1]) > traj.alpha[0, 0, 1]  # its share grows while stuck


def test_multi_task_reports_every_task_and_never_collides(runs):
    _traj, summary = runs["multi_task"]
    s = load_scenario("multi_task")
    assert len(summary["tasks"]) == len(s.tasks)
    for task in summary["tasks"]:
        assert task["satisfied"] != task["missed"]
        assert task["satisfied"] == (task["satisfied_at"] is not None)
    assert summary["robot_collisions"] == 0 and summary["obstacle_collisions"] == 0
    assert summary["min_robot_clearance"] >= 0 and summary["min_obstacle_clearance"] >= 0
    assert json.loads(json.dumps(summary, allow_nan=False)) == summary
    assert all(t["satisfied"] for t in summary["tasks"])
    assert summary["targets_detected"] >= 2  # p3 = 1000: the coverage term shows


@pytest.mark.parametrize("name", ["paper_s1", "paper_s2", "multi_task"])
def test_speed_limit_and_integration(runs, name):
    traj, _ = runs[name]
    s = load_scenario(name)
    assert np.all(np.linalg.norm(traj.u, axis=-1) <= 15.0 * (1 + 1e-9))
    np.testing.assert_array_equal(traj.x[1:], traj.x[:-1] + s.dt * traj.u)
    assert traj.t.shape == (s.steps + 1,) and traj.u.shape == (s.steps, len(s.robots), 2)
    assert traj.alpha.shape == traj.h.shape == (s.steps + 1, len(s.tasks), len(s.robots))


def test_same_seed_same_outputs_bit_for_bit(runs):
    again = simulate(load_scenario("paper_s2"))
    first = runs["paper_s2"]
    for key, value in first[0].arrays().items():
        np.testing.assert_array_equal(value, again[0].arrays()[key])
    assert first[1] == again[1]


def test_backends_agree_on_paper_s1():
    s = load_scenario("paper_s1")
    exact, _ = simulate(s)
    qp, summary = simulate(s, backend="qpsolvers")
    assert summary["qp_failures"] == 0
    # the polygon lets a robot exceed v_max by at most POLYGON_ERROR v_max per step
    bound = POLYGON_ERROR * 15.0 * s.horizon
    assert np.max(np.abs(exact.x - qp.x)) < bound
    assert summary["tasks"][0]["satisfied"]


def test_cli_simulate_writes_everything(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(["simulate", "--scenario", "paper_s1", "--seed", "3", "--out", str(out), "--quiet"])
        == 0
    )
    printed = capsys.readouterr().out
    assert "satisfied" in printed and "collisions" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "paper_s1" and summary["seed"] == 3 and summary["dt"] == 0.05
    assert summary["steps"] == 400
    task = summary["tasks"][0]
    assert set(task) >= {"satisfied", "satisfied_at", "satisfied_by", "deadline", "missed"}
    for key in (
        "robot_collisions",
        "obstacle_collisions",
        "min_robot_clearance",
        "min_obstacle_clearance",
        "relaxed_steps",
        "qp_failures",
    ):
        assert key in summary
    data = np.load(out / "trajectory.npz")
    assert set(data.files) == {
        "t",
        "x",
        "u",
        "alpha",
        "h",
        "u_nominal",
        "satisfied",
        "missed",
        "detected",
        "heading",
        "u_unicycle",
        "obstacles",
        "failed",
    }
    assert not data["failed"].any() and summary["robots"] == [{"failed_at": None}] * 5
    np.testing.assert_array_equal(data["x"][1:], data["x"][:-1] + 0.05 * data["u"])
    assert data["heading"].shape == (401, 5) and np.all(data["heading"] == 0.0)
    assert data["u_unicycle"].shape == (400, 5, 2) and np.all(np.isnan(data["u_unicycle"]))
    assert data["obstacles"].shape == (401, 0, 2)
    for name in ("trajectories.png", "alpha.png", "barrier.png"):
        assert (out / name).stat().st_size > 10_000


def test_cli_gif(tmp_path):
    from PIL import Image

    out = tmp_path / "gif"
    assert main(["simulate", "--scenario", "paper_s2", "--out", str(out), "--quiet", "--gif"]) == 0
    with Image.open(out / "episode.gif") as gif:
        assert gif.n_frames == 101  # every 4th of 401 recorded states


def test_qpsolvers_backend_handles_the_blocked_robot():
    """paper_s2 relaxes deadline rows for many steps: the qpsolvers path must relax the same way."""
    _, exact = simulate(load_scenario("paper_s2"))
    _, qp = simulate(load_scenario("paper_s2"), backend="qpsolvers")
    assert qp["qp_failures"] == 0 and qp["relaxed_steps"] > 0
    assert qp["obstacle_collisions"] == 0 and qp["robot_collisions"] == 0
    assert qp["tasks"][0]["satisfied_by"] == exact["tasks"][0]["satisfied_by"]
    assert qp["tasks"][0]["satisfied_at"] <= 15.0 - 0.5


# the "Scenario files" example of the README: the obstacle on robot 0's path makes the filter relax
# the deadline row, and the task is met inside the margin
MARGIN_LOST = {
    "name": "margin_lost",
    "deadline_margin": 0.5,
    "connectivity": {"center": [250.0, 250.0], "radius": 400.0},
    "robots": [{"position": [30.0, 350.0]}],
    "tasks": [{"center": [250.0, 250.0], "radius": 50.0, "deadline": 15.0}],
    "obstacles": [{"center": [215.0, 300.0], "radius": 25.0}],
}


def test_margin_loss_is_reported(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text(scenario_to_toml(scenario_from_dict(MARGIN_LOST)))
    assert main(["simulate", "--scenario", str(path), "--out", str(tmp_path), "--quiet"]) == 0
    task = json.loads((tmp_path / "summary.json").read_text())["tasks"][0]
    assert task["satisfied"] and task["satisfied_at"] > 15.0 - 0.5
    assert task["margin_met"] is False and task["deadline_relaxed_steps"] > 0
    warning = [line for line in capsys.readouterr().out.splitlines() if line.startswith("warning")]
    assert len(warning) == 1 and "14.50 s" in warning[0] and "relaxed" in warning[0]


@pytest.mark.parametrize("name", ["paper_s1", "paper_s2", "multi_task"])
def test_margin_fields_agree_with_the_outcome(runs, name):
    _, summary = runs[name]
    s = load_scenario(name)
    for task, spec in zip(summary["tasks"], s.tasks, strict=True):
        assert task["margin_met"] == (task["satisfied_at"] <= spec.deadline - s.deadline_margin)
        assert task["deadline_relaxed_steps"] <= summary["relaxed_steps"]
    if len(s.tasks) == 1:  # every relaxation of the paper's scenarios is of the deadline row
        assert summary["tasks"][0]["deadline_relaxed_steps"] == summary["relaxed_steps"]


def test_times_are_rounded_to_the_step(runs, tmp_path):
    _, summary = runs["paper_s2"]
    assert summary["tasks"][0]["satisfied_at"] == 14.45  # not 289 * 0.05 = 14.450000000000001
    assert "14.450000000000001" not in json.dumps(summary)


def test_seed_moves_the_starts_only_with_randomize():
    import splitcbf_env

    s = load_scenario("paper_s2")
    plain = [simulate(s, seed=seed)[0].x for seed in (0, 7)]
    np.testing.assert_array_equal(plain[0], plain[1])  # the baseline draws no random numbers
    a, summary = simulate(s, seed=7, randomize=20.0)
    b, _ = simulate(s, seed=7, randomize=20.0)
    c, _ = simulate(s, seed=8, randomize=20.0)
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x[0], c.x[0])
    assert np.all(np.linalg.norm(a.x[0] - plain[0][0], axis=-1) <= 20.0)
    assert summary["seed"] == 7 and summary["randomize"] == 20.0
    env = splitcbf_env.parallel_env("paper_s2", randomize=20.0)
    env.reset(seed=7)
    np.testing.assert_array_equal(env.world_state.x[0], a.x[0])  # the env's start for seed 7
