"""``benchmarks.search_memory`` (docs/results.md, "Search with memory"): the figure plots every
curve and line it is given; the animation draws the episode's own random layout."""

import dataclasses
import json
import re

import pytest

from benchmarks import search_memory
from splitcbf_env.config import load_scenario
from splitcbf_env.training.search_options import Search


def test_figure_draws_each_curve_and_evaluation(tmp_path):
    curve = tmp_path / "progress.csv"
    curve.write_text(
        "timesteps,wall_s,episodes,window,return,targets,missed,collisions\n"
        "1000,1,4,4,1,2.5,0,0\n2000,2,8,8,1,3.5,0,0\n"
    )
    evaluation = tmp_path / "evaluation.json"
    evaluation.write_text(json.dumps({"summary": {"targets_detected": {"mean": 5.25}}}))
    (ax,) = search_memory.figure([("PPO", curve)], [("frontier", evaluation)]).axes
    lines = ax.get_lines()
    assert list(lines[0].get_ydata()) == [2.5, 3.5]
    assert list(lines[0].get_xdata()) == [0.001, 0.002]
    assert list(lines[1].get_ydata()) == [5.25, 5.25]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["PPO", "frontier: 5.25"]


def test_a_pair_without_a_label_is_refused():
    with pytest.raises(
        SystemExit, match=re.escape("--curve: expected LABEL=PATH, got 'runs/x.csv'")
    ):
        search_memory.main(["figure", "--curve", "runs/x.csv", "--out", "x.png"])


def test_gif_draws_the_random_layout_of_the_episode(tmp_path, monkeypatch):
    short = dataclasses.replace(load_scenario("search"), horizon=0.5)
    layouts = []

    def record(scenario, traj, path):
        layouts.append([t.position for t in scenario.targets])
        path.write_bytes(b"GIF")
        return path

    monkeypatch.setattr(search_memory, "write_gif", record)
    out = tmp_path / "episode.gif"
    search = Search(2, randomize_targets=True)
    for seed in (1000, 1001):
        assert search_memory.gif("frontier", search, seed, out, scenario=short) == out
    fixed = [t.position for t in short.targets]
    assert layouts[0] != fixed and layouts[1] != fixed and layouts[0] != layouts[1]
    assert len(layouts[0]) == len(fixed)


def test_sensing_sorts_every_target_once():
    """Detected, sensed only and never sensed add up to the layout's targets in every episode;
    in one second the team senses only the targets near its starts."""
    short = dataclasses.replace(load_scenario("search"), horizon=1.0)
    search = Search(2, randomize_targets=True)
    found = search_memory.sensing("frontier", search, 2, scenario=short)
    assert sum(found.values()) == pytest.approx(len(short.targets))
    assert 0 < found["never_sensed"] < len(short.targets)
