"""Scenario configuration: built-ins, TOML round trips, and every bad field's error."""

import math
import re
import warnings
from dataclasses import replace

import pytest

from splitcbf_env.cli import main
from splitcbf_env.config import (
    BUILTIN_SCENARIOS,
    Communication,
    ControllerConfig,
    Failure,
    Robot,
    ScenarioError,
    UnreachableTaskWarning,
    builtin_toml,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)

BASE = """
name = "t"
dt = 0.05
horizon = 20.0
[controller]
p1 = 0.5
[sensing]
range = 100.0
[[robots]]
position = [0.0, 0.0]
[[robots]]
position = [100.0, 0.0]
[[tasks]]
center = [200.0, 0.0]
radius = 20.0
deadline = 15.0
[[obstacles]]
center = [50.0, 80.0]
radius = 10.0
"""


UNI = """[[robots]]
position = [100.0, 0.0]
dynamics = "unicycle"
heading = 0.5
omega_max = 3.0
"""
BASE_UNI = BASE.replace("[[robots]]\nposition = [100.0, 0.0]\n", UNI)


def load_text(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_scenario(path)


@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_builtin_round_trips_through_toml(name, tmp_path):
    scenario = load_scenario(name)
    again = load_text(tmp_path, scenario_to_toml(scenario))
    assert again == scenario


def test_paper_s1_matches_section_iv():
    s = load_scenario("paper_s1")
    assert [r.position for r in s.robots] == [
        (30, 350),
        (180, 350),
        (120, 250),
        (400, 300),
        (400, 180),
    ]
    assert {r.radius for r in s.robots} == {15.0} and {r.v_max for r in s.robots} == {15.0}
    assert s.tasks[0].center == (250, 250) and s.tasks[0].radius == 50
    assert s.tasks[0].deadline == 15
    c = s.controller
    assert (c.p1, c.p2, c.p3) == (0.5, 3.0, 0.0)


def test_multi_task_has_what_the_issue_asks():
    s = load_scenario("multi_task")
    assert len(s.tasks) >= 3 and len({t.deadline for t in s.tasks}) == len(s.tasks)
    assert len(s.robots) >= 6 and s.obstacles and s.targets


def test_minimal_file_takes_documented_defaults(tmp_path):
    s = load_text(tmp_path, BASE)
    assert s.deadline_margin == 0.5
    assert s.controller == ControllerConfig()
    assert s.connectivity is None and s.targets == ()
    assert s.robots[0] == Robot((0.0, 0.0), 15.0, 15.0)
    assert s.sensing.sigma == 50.0


BAD = [
    ("dt = 0.05", "dt = 0.0", "dt"),
    ("dt = 0.05", "dt = -1.0", "dt"),
    ("horizon = 20.0", "horizon = 0.0", "horizon"),
    ("horizon = 20.0", "horizon = nan", "horizon"),
    ("horizon = 20.0", "horizon = inf", "horizon"),
    ("deadline = 15.0", "deadline = 0.0", "tasks[0].deadline"),
    ("deadline = 15.0", "deadline = -3.0", "tasks[0].deadline"),
    ("radius = 20.0", "radius = 0.0", "tasks[0].radius"),
    ("radius = 10.0", "radius = -1.0", "obstacles[0].radius"),
    ("position = [100.0, 0.0]", "position = [100.0, 0.0]\nradius = -2.0", "robots[1].radius"),
    ("position = [100.0, 0.0]", "position = [100.0, 0.0]\nv_max = 0.0", "robots[1].v_max"),
    ("position = [100.0, 0.0]", "position = [nan, 0.0]", "robots[1].position"),
    ("position = [100.0, 0.0]", "position = [inf, 0.0]", "robots[1].position"),
    ("position = [100.0, 0.0]", "position = [20.0, 0.0]", "robots[0] and robots[1] overlap"),
    ("center = [50.0, 80.0]", "center = [95.0, 5.0]", "robots[1] starts inside obstacles[0]"),
    ("p1 = 0.5", "p1 = 0.0", "controller.p1"),
    ("p1 = 0.5", "p1 = -1.0", "controller.p1"),
    ("p1 = 0.5", 'p1 = 0.5\nclass_k = "square"', "controller.class_k"),
    ("p1 = 0.5", 'p1 = 0.5\nprotocol = "magic"', "controller.protocol"),
    ("p1 = 0.5", "p1 = 0.5\nbeta = nan", "controller.beta"),
    ("p1 = 0.5", "p1 = 0.5\nfloor_share = 0.7", "controller.floor_share"),
    ("range = 100.0", "range = 0.0", "sensing.range"),
    ("p1 = 0.5", "p1 = 0.5\np4 = 1.0", "unknown key 'p4' in controller"),
    ('name = "t"', 'name = "t"\ncolour = 1', "unknown top-level key 'colour'"),
    ("deadline = 15.0", "deadline = 15.0\nprize = 1", "unknown key 'prize' in tasks[0]"),
    ('name = "t"', "", "missing required key 'name'"),
    ("p1 = 0.5", 'p1 = "half"', "controller.p1 must be a number"),
    ("position = [0.0, 0.0]", "position = [0.0]", "robots[0].position must be a pair"),
    ("radius = 10.0", "radius = 10.0\nvelocity = [nan, 0.0]", "obstacles[0].velocity[0] must be"),
    ("radius = 10.0", "radius = 10.0\nvelocity = [1.0]", "obstacles[0].velocity must be a pair"),
    ("radius = 10.0", 'radius = 10.0\nvelocity = "fast"', "obstacles[0].velocity must be a pair"),
    ("radius = 10.0", "radius = 10.0\nspeed = 3.0", "unknown key 'speed' in obstacles[0]"),
    ("position = [0.0, 0.0]", "position = [0.0, 0.0]\nheading = 1.0", "robots[0].heading is for"),
    ("position = [0.0, 0.0]", "position = [0.0, 0.0]\nomega_max = 1.0", "robots[0].omega_max is"),
    ("position = [0.0, 0.0]", "position = [0.0, 0.0]\nlookahead = 1.0", "robots[0].lookahead is"),
]


BAD_UNI = [
    (UNI, UNI.replace('"unicycle"', '"car"'), "robots[1].dynamics must be one of"),
    (UNI, UNI.replace("heading = 0.5", "heading = nan"), "robots[1].heading must be finite"),
    (UNI, UNI.replace("heading = 0.5", 'heading = "north"'), "robots[1].heading must be a number"),
    (UNI, UNI.replace("omega_max = 3.0", "omega_max = 0.0"), "robots[1].omega_max must be > 0"),
    (UNI, UNI.replace("omega_max = 3.0", "lookahead = 5.0"), "robots[1].omega_max is required"),
    (UNI, UNI.replace("omega_max = 3.0", "omega_max = 70.0"), "robots[1].omega_max * dt must be"),
    (UNI, UNI + "lookahead = -1.0\n", "robots[1].lookahead must be > 0"),
    (UNI, UNI + "lookahead = 0.3\n", "robots[1].lookahead must be > v_max * dt / 2"),
    (UNI, UNI + "lookahead = 20.0\n", "robots[1].lookahead (20.0) must be < tasks[0].radius"),
    (UNI, UNI.replace('dynamics = "unicycle"\n', ""), "robots[1].heading is for unicycles only"),
    (
        UNI,
        UNI.replace("heading = 0.5", "heading = 3.14159").replace("100.0, 0.0", "40.0, 0.0")
        + "lookahead = 12.0\n",
        "robots[0] and robots[1] overlap at the start (look-ahead discs",
    ),
    (
        UNI,
        UNI.replace("heading = 0.5", "heading = 1.89").replace("100.0, 0.0", "60.0, 50.0")
        + "lookahead = 10.0\n",
        "robots[1] starts inside obstacles[0] (look-ahead discs",
    ),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_bad_field_is_named(tmp_path, old, new, message):
    assert old in BASE
    with pytest.raises(ScenarioError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_text(tmp_path, BASE.replace(old, new, 1))


@pytest.mark.parametrize(("old", "new", "message"), BAD_UNI)
def test_bad_unicycle_field_is_named(tmp_path, old, new, message):
    load_text(tmp_path, BASE_UNI)  # the base itself is valid
    with pytest.raises(ScenarioError, match=re.escape(message)):
        load_text(tmp_path, BASE_UNI.replace(old, new, 1))


def test_robot_outside_connectivity_is_rejected(tmp_path):
    text = BASE + "[connectivity]\ncenter = [0.0, 0.0]\nradius = 50.0\n"
    with pytest.raises(ScenarioError, match=r"robots\[1\] starts outside the connectivity"):
        load_text(tmp_path, text)


def test_no_robots_or_tasks_is_rejected():
    data = {"name": "x", "robots": [], "tasks": [{"center": [0, 0], "radius": 1, "deadline": 1}]}
    with pytest.raises(ScenarioError, match="robots"):
        scenario_from_dict(data)


def test_unreachable_task_is_accepted_with_a_warning(tmp_path):
    with pytest.warns(UnreachableTaskWarning, match=r"tasks\[0\]"):
        s = load_text(tmp_path, BASE.replace("deadline = 15.0", "deadline = 1.0"))
    assert s.tasks[0].deadline == 1.0


def test_reachable_task_gives_no_warning(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_text(tmp_path, BASE)


def test_unknown_scenario_source_lists_builtins():
    with pytest.raises(ScenarioError, match="paper_s1"):
        load_scenario("no_such_scenario")


def test_frozen():
    s = load_scenario("paper_s1")
    with pytest.raises(AttributeError):
        s.dt = 1.0  # type: ignore[misc]
    with pytest.raises(ScenarioError, match="dt"):
        replace(s, dt=math.nan)


def test_cli_lists_and_shows(capsys, tmp_path):
    assert main(["scenarios"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in BUILTIN_SCENARIOS)
    assert main(["scenario", "show", "paper_s2"]) == 0
    shown = capsys.readouterr().out
    assert shown == builtin_toml("paper_s2")
    assert load_text(tmp_path, shown) == load_scenario("paper_s2")


def test_cli_reports_bad_scenario(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE.replace("dt = 0.05", "dt = -1.0"))
    assert main(["simulate", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "dt must be > 0" in capsys.readouterr().err


FAILURES = [
    ("[[failures]]\nrobot = 2\nat = 1.0\n", r"failures\[0\]\.robot: unknown robot index 2"),
    ("[[failures]]\nrobot = -1\nat = 1.0\n", r"failures\[0\]\.robot must be a robot index"),
    ("[[failures]]\nrobot = 1.0\nat = 1.0\n", r"failures\[0\]\.robot must be a robot index"),
    ("[[failures]]\nrobot = true\nat = 1.0\n", r"failures\[0\]\.robot must be a robot index"),
    ("[[failures]]\nrobot = 1\nat = -0.5\n", r"failures\[0\]\.at must be >= 0"),
    ("[[failures]]\nrobot = 1\nat = nan\n", r"failures\[0\]\.at must be finite"),
    ("[[failures]]\nrobot = 1\n", r"failures\[0\]: .*'at'"),
    ("[[failures]]\nrobot = 1\nat = 1.0\nwhen = 2\n", r"unknown key 'when' in failures\[0\]"),
    (
        (
            "[[failures]]\nrobot = 1\nat = 1.0\n[[failures]]\nrobot = 0\nat = 2.0\n"
            "[[failures]]\nrobot = 1\nat = 3.0\n"
        ),
        r"failures\[2\]\.robot: robot 1 already fails in failures\[0\]",
    ),
    ("[communication]\nrange = 0.0\n", r"communication\.range must be > 0"),
    ("[communication]\nrange = -5.0\n", r"communication\.range must be > 0"),
    ("[communication]\nrange = inf\n", r"communication\.range must be finite"),
    ("[communication]\ndropout = 1.0\n", r"communication\.dropout must be < 1"),
    ("[communication]\ndropout = -0.1\n", r"communication\.dropout must be >= 0"),
    ("[communication]\nrange = 100.0\nlatency = 1\n", r"unknown key 'latency' in communication"),
]


@pytest.mark.parametrize(("table", "message"), FAILURES)
def test_bad_failure_or_communication_is_named(tmp_path, table, message):
    with pytest.raises(ScenarioError, match=message):
        load_text(tmp_path, BASE + table)


def test_failures_and_communication_round_trip(tmp_path):
    text = BASE + (
        "[communication]\nrange = 150.0\ndropout = 0.1\n"
        "[[failures]]\nrobot = 1\nat = 4.5\n[[failures]]\nrobot = 0\nat = 0\n"
    )
    s = load_text(tmp_path, text)
    assert s.failures == (Failure(1, 4.5), Failure(0, 0.0))
    assert s.communication == Communication(150.0, 0.1)
    assert load_text(tmp_path, scenario_to_toml(s)) == s
    unlimited = load_text(tmp_path, BASE + "[communication]\ndropout = 0.2\n")
    assert unlimited.communication == Communication(None, 0.2)
    assert load_text(tmp_path, scenario_to_toml(unlimited)) == unlimited
    assert (
        load_text(tmp_path, BASE).failures == () and load_text(tmp_path, BASE).communication is None
    )


def test_failure_builtin_is_paper_s1_with_the_largest_share_failing():
    s, paper = load_scenario("failure"), load_scenario("paper_s1")
    assert s.robots == paper.robots and s.tasks == paper.tasks and s.controller == paper.controller
    assert s.failures == (Failure(1, 5.0),)  # robot 1 holds the largest share (0.274) at t = 0
