"""Scenario configuration: built-ins, TOML round trips (hostile names included), every bad field's
error, the documented ranges of every number and their edges."""

import math
import random
import re
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from splitcbf_env.cli import main
from splitcbf_env.config import (
    BUILTIN_SCENARIOS,
    MAX_SPLIT_STEP,
    MAX_STEPS,
    RANGES,
    Communication,
    ControllerConfig,
    Failure,
    FastObstacleWarning,
    Obstacle,
    Range,
    Robot,
    Scenario,
    ScenarioError,
    ScenarioWarning,
    Task,
    UnreachableTaskWarning,
    builtin_toml,
    check_randomize,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)
from splitcbf_env.simulate import simulate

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


HOSTILE = [
    ("dt = 0.05", "dt = 1e-320", "dt must be in [1e-6, 10], got 1e-320"),
    (
        "radius = 20.0",
        "radius = 1" + "0" * 399,
        "tasks[0].radius must be in [1e-6, 1e6], got an integer of 400 digits",
    ),
    ("p1 = 0.5", "p1 = 5e-324", "controller.p1 must be in [1e-6, 1e6], got 5e-324"),
    ("range = 100.0", "range = 1e-300", "sensing.range must be in [1e-6, 1e6], got 1e-300"),
    (
        "dt = 0.05\nhorizon = 20.0",
        "dt = 1e-9\nhorizon = 1e12",
        "dt must be in [1e-6, 10], got 1e-09",
    ),
    (
        "dt = 0.05",
        "dt = 1e-6",
        "horizon / dt must be at most 10000000 steps, got 20 / 1e-06 = 2e+07",
    ),
    ("deadline = 15.0", "deadline = 1e300", "tasks[0].deadline must be in [1e-6, 1e6], got 1e+300"),
    (
        "position = [100.0, 0.0]",
        "position = [1e200, 1e200]",
        "robots[1].position[0] must be in [-1e6, 1e6], got 1e+200",
    ),
    (
        "p1 = 0.5",
        "p1 = 0.5\nbeta = 1e12",
        "controller.beta must be in [0, 1e3], got 1000000000000.0",
    ),
    (
        "p1 = 0.5",
        "p1 = 0.5\nbeta = 1000.0\n[[tasks]]\ncenter = [0.0, 300.0]\nradius = 9.0\ndeadline = 3e3",
        "controller.beta * dt * the latest deadline must be <= 1e5, got 1000 * 0.05 * 3000 = 1.5e+05",
    ),
    (
        "radius = 10.0",
        "radius = 10.0\nvelocity = [0.0, -2e6]",
        "obstacles[0].velocity[1] must be in",
    ),
    ("center = [50.0, 80.0]", "center = [50.0, -1e7]", "obstacles[0].center[1] must be in"),
    (
        "range = 100.0",
        "range = 100.0\nfootprint = 1e-7",
        "sensing.footprint must be in [1e-6, 1e6]",
    ),
    ("p1 = 0.5", "p1 = 0.5\np3 = 1e7", "controller.p3 must be in [0, 1e6], got 10000000.0"),
    (
        'name = "t"',
        f'name = "{"n" * 201}"',
        "name must be a string of 1 to 200 characters, got 'nnn",
    ),
    (
        "deadline = 15.0",
        "deadline = 15.0\n[[failures]]\nrobot = " + "7" * 400 + "\nat = 1.0",
        "integer of 400 digits",
    ),
]


@pytest.mark.parametrize(("old", "new", "message"), HOSTILE)
def test_hostile_number_is_refused_naming_the_field(tmp_path, old, new, message):
    assert old in BASE
    with pytest.raises(ScenarioError, match=re.escape(message)) as err:
        load_text(tmp_path, BASE.replace(old, new, 1))
    assert "\n" not in str(err.value) and len(str(err.value)) < 200


def test_unicycle_heading_is_bounded():
    with pytest.raises(
        ScenarioError, match=re.escape("heading must be in [-1e3, 1e3], got 10000.0")
    ):
        Robot((0.0, 0.0), dynamics="unicycle", heading=1e4, omega_max=1.0)


def test_name_that_cannot_be_written_is_refused():
    data = tomllib.loads(BASE)
    with pytest.raises(ScenarioError, match="name must be Unicode text"):
        scenario_from_dict({**data, "name": "lone \ud800 surrogate"})


@pytest.mark.parametrize("value", [1e308, -1.0, math.nan, math.inf, "1", True, 10**400])
def test_randomize_radius_is_bounded(value):
    with pytest.raises(ScenarioError, match=r"^randomize must be"):
        check_randomize(value)


def test_randomize_edges_are_accepted():
    assert check_randomize(0) == 0.0 and check_randomize(1e6) == 1e6


@pytest.mark.parametrize("data", [bytes(range(128, 256)), random.Random(0).randbytes(4096)])
def test_binary_scenario_file_is_one_clean_line(tmp_path, capsys, data):
    path = tmp_path / "noise.toml"
    path.write_bytes(data)
    with pytest.raises(ScenarioError, match=r"not a TOML text file \(invalid UTF-8 at byte \d+\)"):
        load_scenario(path)
    assert main(["simulate", "--scenario", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a TOML text file" in err and "Traceback" not in err


def test_unreadable_source_is_a_scenario_error():
    with pytest.raises(ScenarioError, match=r"^.x+\.\.\.: cannot read: "):
        load_scenario("x" * 5000)


@pytest.mark.parametrize("kind", sorted(RANGES))
def test_range_edges(kind):
    r = RANGES[kind]
    below, above = math.nextafter(r.low, -math.inf), math.nextafter(r.high, math.inf)
    assert r.low in r and below not in r and above not in r
    assert (r.high in r) is not r.open_high
    assert math.nextafter(r.high, -math.inf) in r


def test_edge_values_inside_the_ranges_load(tmp_path):
    """Values on the closed ends of the ranges (and exactly MAX_STEPS steps) are accepted."""
    text = (
        BASE.replace("dt = 0.05", "dt = 1e-6")
        .replace("horizon = 20.0", "horizon = 10.0")
        .replace("deadline = 15.0", "deadline = 1e6")
        .replace("position = [0.0, 0.0]", "position = [-1e6, 1e6]\nv_max = 1e6\nradius = 1e-6")
        .replace("p1 = 0.5", "p1 = 1e-6\np2 = 1e6\np3 = 1e6\nbeta = 1000.0\ngain = 1e6")
        .replace("range = 100.0", "range = 1e-6\ndetection_radius = 1e6\nfootprint = 1e-6")
        .replace("radius = 10.0", "radius = 1e6\nvelocity = [-1e6, 1e6]")
        .replace("center = [50.0, 80.0]", "center = [1e6, -1e6]")
    )
    with pytest.warns(FastObstacleWarning, match=r"obstacles\[0\] moves at 1.41e\+06"):
        s = load_text(tmp_path, text)
    assert s.steps == MAX_STEPS and s.robots[0].position == (-1e6, 1e6)
    assert s.controller.beta * s.dt * s.tasks[0].deadline == 1e3
    coarse = load_text(tmp_path, BASE.replace("dt = 0.05", "dt = 10.0"))
    assert coarse.steps == 2
    with pytest.raises(ScenarioError, match="horizon / dt"):
        replace(s, horizon=10.000001)


def test_largest_split_step_keeps_alpha_summing_to_one(tmp_path):
    """At beta dt deadline = MAX_SPLIT_STEP the coefficients of eq. 10 still sum to 1 (1e-9)."""
    text = (
        BASE.replace("dt = 0.05", "dt = 1.0")
        .replace("horizon = 20.0", "horizon = 30.0")
        .replace("deadline = 15.0", f"deadline = {MAX_SPLIT_STEP}")
        .replace("p1 = 0.5", "p1 = 0.5\nbeta = 1.0")
    )
    s = load_text(tmp_path, text)
    total = simulate(s)[0].alpha.sum(axis=-1)
    assert np.abs(total - 1.0).max() < 1e-9
    with pytest.raises(ScenarioError, match="latest deadline"):
        replace(s, controller=replace(s.controller, beta=1.0 + 1e-9))


def test_readme_lists_every_range():
    readme = (Path(__file__).parents[1] / "README.md").read_text("utf-8")
    section = readme.split("## Scenario files")[1].split("\n## ")[0]
    for r in RANGES.values():
        assert f"| {r.fields} | {r} |" in section
    assert "at most 1e7 steps" in section and MAX_STEPS == 10**7
    assert "at most 1e5" in section and MAX_SPLIT_STEP == 1e5
    assert str(Range(0.0, 0.5, "", open_high=True)) == "[0, 0.5)"


HOSTILE_NAMES = [
    'say "hi"',
    "back\\slash\\",
    "new\nline\r\n",
    "ünïcødé ✓ 日本語 🤖",
    "a]b = c",
    '"\nname = "injected"\ndt = 1.0\n#',
    '[controller]\nbeta = 9\n"',
    "\x00\x01\x08\t\x0b\x0c\x1b\x1f\x7f ctrl",
    "'single' \"\"\" '''",
    "\\u0041 \\n literal",
    "\u2028\u2029\ufeff",
]


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_hostile_name_round_trips_through_toml(tmp_path, name):
    s = replace(load_text(tmp_path, BASE), name=name)
    text = scenario_to_toml(s)
    assert set(tomllib.loads(text)) == {
        "name",
        "dt",
        "horizon",
        "deadline_margin",
        "controller",
        "sensing",
        "robots",
        "tasks",
        "obstacles",
    }
    again = load_text(tmp_path, text)
    assert again == s and again.name == name


def _unreachable() -> Scenario:
    return Scenario("u", (Robot((0.0, 0.0)),), (Task((1000.0, 0.0), 10.0, 1.0),))


def test_scenario_warnings_share_a_class_and_name_the_callers_line(tmp_path):
    assert issubclass(UnreachableTaskWarning, ScenarioWarning)
    assert issubclass(ScenarioWarning, UserWarning)
    path = tmp_path / "far.toml"
    path.write_text(BASE.replace("deadline = 15.0", "deadline = 1.0"))
    for make in (
        _unreachable,
        lambda: load_scenario(path),
        lambda: replace(_unreachable(), dt=0.1),
    ):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            make()
        assert [w.category for w in caught] == [UnreachableTaskWarning] * len(caught) and caught
        assert all(w.filename == __file__ for w in caught)


def _first_overlap_pairwise(
    robots: tuple[Robot, ...], obstacles: tuple[Obstacle, ...]
) -> str | None:
    """The start check's answer by the definition: robot i against every robot j > i, then
    every obstacle, in order (bodies only: the teams below have no unicycles)."""
    for i, a in enumerate(robots):
        for j in range(i + 1, len(robots)):
            if math.dist(a.position, robots[j].position) < a.radius + robots[j].radius:
                return f"robots[{i}] and robots[{j}] overlap at the start"
        for k, obs in enumerate(obstacles):
            if math.dist(a.position, obs.center) < a.radius + obs.radius:
                return f"robots[{i}] starts inside obstacles[{k}]"
    return None


def test_start_overlaps_of_large_teams_are_found_in_pairwise_order():
    """The cell-sorted start check names the first overlap of the pairwise loop: random teams of
    mixed sizes with touching, coincident and overlapping pairs, across many cells."""
    rng = random.Random(3)
    task = (Task((0.0, 0.0), 20.0, 1e5),)
    checked = 0
    for trial in range(300):
        n, width = rng.randint(2, 60), rng.choice([30.0, 300.0, 3e4])
        xy = [(rng.uniform(-width, width), rng.uniform(-width, width)) for _ in range(n)]
        radii = [rng.choice([1e-6, 1.0, 5.0, rng.uniform(0.1, 40.0)]) for _ in range(n)]
        if trial % 3 == 0:  # two robots exactly touching
            xy[1] = (xy[0][0] + radii[0] + radii[1], xy[0][1])
        if trial % 5 == 0:
            xy[-1] = xy[rng.randrange(n - 1)]
        obstacles = tuple(
            Obstacle((rng.uniform(-width, width), rng.uniform(-width, width)), rng.uniform(1, 30))
            for _ in range(rng.randint(0, 4))
        )
        robots = tuple(Robot(p, r, 10.0) for p, r in zip(xy, radii, strict=True))
        got = None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ScenarioWarning)
            try:
                Scenario(name="t", robots=robots, tasks=task, obstacles=obstacles)
            except ScenarioError as exc:
                got = str(exc)
        assert got == _first_overlap_pairwise(robots, obstacles), trial
        checked += got is not None
    assert 50 < checked < 300  # both answers occur


def test_start_check_of_ten_thousand_robots_names_the_one_overlap():
    """A ring of 10,000 robots with one overlapping pair far along it (found in about N work)."""
    n, ring = 10_000, 10_000 * 30.0 / (2.0 * math.pi)
    xy = [
        (ring * math.cos(2 * math.pi * k / n), ring * math.sin(2 * math.pi * k / n))
        for k in range(n)
    ]
    xy[9000] = (xy[8999][0] + 3.0, xy[8999][1])
    robots = tuple(Robot(p, 5.0, 10.0) for p in xy)
    with pytest.raises(ScenarioError, match=r"robots\[8999\] and robots\[9000\] overlap"):
        Scenario(name="ring", robots=robots, tasks=(Task((0.0, 0.0), 20.0, 1e4),))
