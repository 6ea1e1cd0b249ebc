"""The figures name what they draw, mark missed tasks, and stay bounded for any team or value."""

import warnings

import numpy as np
import pytest
from matplotlib.collections import LineCollection

from splitcbf_env import plotting
from splitcbf_env.config import UnreachableTaskWarning, scenario_from_dict
from splitcbf_env.plotting import FigureWarning, plot_all
from splitcbf_env.simulate import Trajectory

SMALL = {
    "name": "legend",
    "dt": 0.05,
    "horizon": 2.0,
    "robots": [
        {"position": [0.0, 0.0]},
        {"position": [0.0, 100.0], "dynamics": "unicycle", "omega_max": 3.0},
    ],
    "tasks": [
        {"center": [400.0, 0.0], "radius": 20.0, "deadline": 1.0},
        {"center": [60.0, 100.0], "radius": 20.0, "deadline": 1.5},
    ],
    "targets": [{"position": [30.0, 105.0]}, {"position": [400.0, 400.0]}],
    "obstacles": [{"center": [200.0, 200.0], "radius": 15.0}],
    "connectivity": {"center": [100.0, 100.0], "radius": 400.0},
}


def _scenario(data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTaskWarning)
        return scenario_from_dict(data)


def _trajectory(scenario, steps=None, satisfied=None, detected=None):
    """A made-up recording: every robot moves right at 1 unit per step (no simulation)."""
    n, m, k = len(scenario.robots), len(scenario.tasks), len(scenario.targets)
    t = np.arange((steps or scenario.steps) + 1) * scenario.dt
    start = np.array([r.position for r in scenario.robots], dtype=float)
    x = start + np.arange(len(t))[:, None, None] * np.array([1.0, 0.0])
    sat = np.zeros((len(t), m), bool) if satisfied is None else satisfied
    deadlines = np.array([task.deadline for task in scenario.tasks])
    found = np.zeros((len(t), k), bool) if detected is None else detected
    return Trajectory(
        t=t,
        x=x,
        u=np.ones((len(t) - 1, n, 2)),
        alpha=np.full((len(t), m, n), 1.0 / n),
        h=np.ones((len(t), m, n)),
        u_nominal=np.ones((len(t) - 1, n, 2)),
        satisfied=sat,
        missed=~sat & (t[:, None] > deadlines),
        detected=found,
        heading=np.zeros((len(t), n)),
        u_unicycle=np.zeros((len(t) - 1, n, 2)),
        obstacles=np.tile([o.center for o in scenario.obstacles], (len(t), 1, 1)).reshape(
            len(t), -1, 2
        ),
        failed=np.zeros((len(t), n), bool),
        v=np.zeros((len(t), n, 2)),
        a=np.full((len(t) - 1, n, 2), np.nan),
    )


def _capture(monkeypatch):
    """Record the figures instead of writing them: ``{file name: figure}``."""
    figures = {}
    monkeypatch.setattr(
        plotting.Figure, "savefig", lambda fig, path, **_: figures.update({path.name: fig})
    )
    return figures


def _legend(fig):
    return [text.get_text() for ax in fig.axes for text in ax.get_legend().get_texts()]


def test_the_trajectory_legend_names_every_kind_of_mark(tmp_path, monkeypatch):
    figures = _capture(monkeypatch)
    scenario = _scenario(SMALL)
    sat = np.zeros((scenario.steps + 1, 2), bool)
    sat[10:, 1] = True  # task 1 met at 0.5 s, task 0 missed (deadline 1 s, horizon 2 s)
    found = np.zeros((scenario.steps + 1, 2), bool)
    found[5:, 0] = True
    summary = {"tasks": [{"warning_at": 0.4}, {"warning_at": None}]}
    plot_all(scenario, _trajectory(scenario, satisfied=sat, detected=found), tmp_path, summary)
    names = _legend(figures["trajectories.png"])
    for entry in (
        "robot 0",
        "robot 1",
        "start",
        "end",
        "task 0, missed",
        "task 1, met at 0.50 s",
        "safe set at t=0 (task's colour)",
        "safe set at t=t_m/2",
        "obstacle",
        "target, undetected",
        "target, detected",
        "connectivity region",
        "heading (unicycle, every 2 s)",
    ):
        assert entry in names, entry
    texts = [t.get_text() for t in figures["trajectories.png"].axes[0].texts]
    assert any("missed" in t and "warned at 0.4 s" in t for t in texts)
    undetected, detected = figures["trajectories.png"].axes[0].collections[-2:]
    assert len(undetected.get_offsets()) == len(detected.get_offsets()) == 1
    assert not np.array_equal(undetected.get_paths()[0].vertices, detected.get_paths()[0].vertices)
    for name in ("alpha.png", "barrier.png"):
        axes = figures[name].axes
        assert (
            axes[0].get_title(loc="right") == "task 0: missed"
            and axes[1].get_title(loc="right") == "task 1: met at 0.50 s"
        )
        assert "early warning at 0.4 s" in _legend(figures[name])


def _many(n):
    side = int(np.ceil(np.sqrt(n)))
    robots = [{"position": [30.0 * (i % side), 30.0 * (i // side)]} for i in range(n)]
    return {
        "name": "many",
        "dt": 0.1,
        "horizon": 30.0,
        "robots": robots,
        "tasks": [{"center": [0.0, -300.0], "radius": 20.0, "deadline": 1e6}] * 8,
    }


def test_thousands_of_robots_and_the_largest_deadline_stay_bounded(tmp_path, monkeypatch):
    figures = _capture(monkeypatch)
    scenario = _scenario(_many(3000))
    with pytest.warns(FigureWarning) as caught:
        plot_all(scenario, _trajectory(scenario), tmp_path)
    said = " ".join(str(w.message) for w in caught)
    assert "the legend names 8 of 3000 robots" in said
    assert "paths drawn through every" in said and "tasks 0-5 of 8 shown" in said
    assert "the safe sets of tasks 0, 1, 2" in said  # radius ~1e6: around the view
    traj_fig = figures["trajectories.png"]
    ax = traj_fig.axes[0]
    paths = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(paths) == 1 and sum(len(s) for s in paths[0].get_segments()) <= plotting.MAX_POINTS
    assert len(ax.get_children()) < 100 and len(_legend(traj_fig)) < 40
    assert "... 2992 more robots" in _legend(traj_fig)
    for name in ("alpha.png", "barrier.png"):
        axes = figures[name].axes
        assert len(axes) == plotting.MAX_PANELS
        assert axes[0].get_xlim() == (0.0, 30.0)  # not stretched to the deadline
        assert axes[0].get_title(loc="right").endswith("(deadline 1e+06 s, after the horizon)")


def test_non_finite_and_huge_values_are_left_out_and_said(tmp_path):
    scenario = _scenario(SMALL)
    traj = _trajectory(scenario)
    traj.x[5:, 0] = np.nan
    traj.x[3, 1] = np.inf
    traj.h[:, 0, 0] = 1e300
    traj.h[4, 1, 1] = -np.inf
    with pytest.warns(FigureWarning, match="non-finite"):
        paths = plot_all(scenario, traj, tmp_path)
    assert all(p.stat().st_size > 0 for p in paths)


def test_progress_is_called_once_per_figure(tmp_path, monkeypatch):
    figures = _capture(monkeypatch)
    scenario = _scenario(SMALL)
    calls = []
    plot_all(scenario, _trajectory(scenario), tmp_path, progress=calls.append)
    assert calls == [1] * len(figures) == [1, 1, 1]


def test_a_frame_with_a_robot_far_away_leaves_its_label_out():
    from splitcbf_env.render import Renderer, draw_recorded

    scenario = _scenario(SMALL)
    traj = _trajectory(scenario)
    traj.x[10:, 1] = 1e200
    renderer = Renderer(scenario, points=traj.x[:5])
    assert draw_recorded(renderer, traj, 15).shape[-1] == 3
    assert renderer.labels[0].get_visible() and not renderer.labels[1].get_visible()
    draw_recorded(renderer, traj, 5)
    assert renderer.labels[1].get_visible()
    renderer.close()
