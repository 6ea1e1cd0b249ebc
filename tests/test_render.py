"""What the animation draws is what happened: task outcomes, detections, nominal arrows, colours."""

import warnings

import numpy as np
import pytest
from matplotlib.colors import to_rgb

from splitcbf_env.config import UnreachableTaskWarning, scenario_from_dict
from splitcbf_env.render import (
    DETECTED_COLOR,
    MISSED_COLOR,
    Renderer,
    draw_recorded,
    robot_colors,
    write_gif,
)
from splitcbf_env.simulate import simulate

# two robots; task 0 cannot be reached within its 1 s deadline, task 1 is met; target 0 lies on
# robot 1's way to task 1, target 1 far from everything; p3 > 0 so u_nominal has a coverage term
SCENARIO = {
    "name": "truth",
    "dt": 0.05,
    "horizon": 8.0,
    "controller": {"p3": 300.0},
    "robots": [{"position": [0.0, 0.0]}, {"position": [0.0, 200.0]}],
    "tasks": [
        {"center": [300.0, 0.0], "radius": 20.0, "deadline": 1.0},
        {"center": [60.0, 200.0], "radius": 20.0, "deadline": 6.0},
    ],
    "targets": [{"position": [30.0, 205.0]}, {"position": [400.0, 400.0]}],
}


@pytest.fixture(scope="module")
def run():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnreachableTaskWarning)
        scenario = scenario_from_dict(SCENARIO)
    traj, summary = simulate(scenario)
    return scenario, traj, summary


@pytest.fixture(scope="module")
def gif(run, tmp_path_factory):
    """The run's GIF, written once for the tests that read it, and its progress calls."""
    scenario, traj, _ = run
    calls = []
    path = write_gif(
        scenario, traj, tmp_path_factory.mktemp("gif") / "a.gif", progress=calls.append
    )
    return path, calls


def test_recorded_outcomes_match_the_summary(run):
    _, traj, summary = run
    assert traj.satisfied.shape == traj.missed.shape == (len(traj.t), 2)
    assert traj.detected.shape == (len(traj.t), 2) and traj.u_nominal.shape == traj.u.shape
    assert summary["tasks"][0]["missed"] and summary["tasks"][1]["satisfied"]
    first = int(np.argmax(traj.satisfied[:, 1]))
    assert traj.t[first] == pytest.approx(summary["tasks"][1]["satisfied_at"], abs=1e-9)
    assert np.all(traj.alpha[-1] == 0)  # both resolved: alpha alone cannot tell met from missed
    assert traj.missed[-1, 0] and not traj.satisfied[-1, 0]
    assert int(traj.detected[-1].sum()) == summary["targets_detected"] == 1


def test_missed_task_is_drawn_missed_and_met_task_done(run):
    scenario, traj, summary = run
    renderer = Renderer(scenario, points=traj.x)
    draw_recorded(renderer, traj, len(traj.t) - 1)
    missed, done = (text.get_text() for text in renderer.countdown)
    assert "missed" in missed and "done" not in missed
    assert to_rgb(renderer.tasks[0].get_facecolor()) == to_rgb(MISSED_COLOR)
    assert to_rgb(renderer.tasks[1].get_facecolor()) != to_rgb(MISSED_COLOR)
    assert done.endswith(f"done at {summary['tasks'][1]['satisfied_at']:.2f} s")
    assert not renderer.safe[0].get_visible() and not renderer.safe[1].get_visible()
    k = len(traj.t) - 1  # the env passes no outcomes but satisfied: missed follows the rule
    renderer.frame(
        traj.t[k], traj.x[k], traj.alpha[k], traj.satisfied[k], traj.detected[k], traj.u[-1]
    )
    assert "missed" in renderer.countdown[0].get_text()
    assert renderer.countdown[1].get_text().endswith("done")
    draw_recorded(renderer, traj, 0)
    assert all(text.get_text().endswith("s left") for text in renderer.countdown)
    assert renderer.safe[0].get_visible() and renderer.safe_labels[1].get_text() == "safe set 1"
    renderer.close()


def test_detected_targets_are_grey_and_the_nominal_arrow_is_drawn(run):
    scenario, traj, _ = run
    renderer = Renderer(scenario, points=traj.x)
    k = int(np.argmax(traj.detected[:, 0]))
    assert 0 < k < len(traj.u)
    draw_recorded(renderer, traj, k)
    colors = renderer.targets.get_facecolors()[:, :3]
    np.testing.assert_allclose(colors[0], to_rgb(DETECTED_COLOR))
    np.testing.assert_allclose(colors[1], to_rgb("k"))
    draw_recorded(renderer, traj, k - 1)
    np.testing.assert_allclose(renderer.targets.get_facecolors()[0, :3], to_rgb("k"))
    gap = np.linalg.norm(traj.u_nominal - traj.u, axis=-1).max(axis=-1)
    j = int(np.argmax(gap > 1.0))  # a step where the filter changed the nominal velocity
    assert gap[j] > 1.0
    draw_recorded(renderer, traj, j)
    np.testing.assert_array_equal(renderer.u_nom.U, traj.u_nominal[j, :, 0])
    np.testing.assert_array_equal(renderer.u_nom.V, traj.u_nominal[j, :, 1])
    np.testing.assert_array_equal(renderer.u_safe.U, traj.u[j, :, 0])
    assert renderer.u_nom.get_visible() and renderer.u_nom.width > renderer.u_safe.width
    renderer.close()


@pytest.mark.parametrize("name", ["paper_s1", "multi_task", "search"])
def test_axes_fill_the_frame_above_the_legend(name):
    from splitcbf_env import load_scenario
    from splitcbf_env.render import LEGEND_STRIP

    renderer = Renderer(load_scenario(name))
    width, height = renderer.fig.get_size_inches() - (0.0, LEGEND_STRIP)
    x, y, w, h = renderer.ax.get_position().bounds
    assert (
        (x, w) == (0.0, 1.0)
        and y + h == pytest.approx(1.0)
        and y * (height + LEGEND_STRIP) == pytest.approx(LEGEND_STRIP)
    )
    renderer.canvas.draw()
    legend = renderer.legend.get_window_extent()
    assert legend.y1 <= renderer.ax.get_window_extent().y0 + 1  # below the map, not over it
    (x0, x1), (y0, y1) = renderer.ax.get_xlim(), renderer.ax.get_ylim()
    assert (y1 - y0) / (x1 - x0) == pytest.approx(height / width, rel=0.02)  # no blank band
    for p in [r.position for r in renderer.scenario.robots]:
        assert x0 < p[0] < x1 and y0 < p[1] < y1
    renderer.close()


@pytest.mark.parametrize("n", [1, 5, 7, 8, 18, 19, 40])
def test_robot_colours_are_distinct_and_never_grey(n):
    colors = np.array([to_rgb(c) for c in robot_colors(n)])
    assert len({tuple(np.round(c, 6)) for c in colors}) == n
    assert np.all(np.ptp(colors, axis=1) > 0.1)  # grey has r = g = b
    if n <= 7:
        assert [tuple(c) for c in colors] == [to_rgb(f"C{i}") for i in range(n)]


def test_gif_has_one_frame_per_fourth_state(run, gif):
    from PIL import Image

    _, traj, _ = run
    with Image.open(gif[0]) as frames:
        assert frames.n_frames == len(range(0, len(traj.t), 4))


def test_render_before_reset_says_to_reset():
    import splitcbf_env

    env = splitcbf_env.parallel_env("paper_s1", render_mode="rgb_array")
    with pytest.raises(RuntimeError, match=r"before reset\(\): call env.reset\(\) first"):
        env.render()
    env.reset(seed=0)
    assert env.render().dtype == np.uint8


def test_human_mode_without_a_display_warns_once(monkeypatch):
    import matplotlib

    import splitcbf_env

    monkeypatch.setattr(matplotlib, "get_backend", lambda: "agg")
    env = splitcbf_env.parallel_env("paper_s1", render_mode="human")
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # counts every call, not Python's once per place
        assert env.render() is None
        env.step({a: np.zeros(2) for a in env.agents})  # draws again: no second warning
    said = [str(w.message) for w in caught if "interactive matplotlib backend" in str(w.message)]
    assert len(said) == 1 and "render_mode='rgb_array'" in said[0]
    env.close()


def test_frames_are_large_and_labels_name_the_shares(run):
    from splitcbf_env.render import LEGEND_STRIP

    scenario, traj, _ = run
    renderer = Renderer(scenario, points=traj.x)
    frame = draw_recorded(renderer, traj, 0)
    assert max(frame.shape[1], frame.shape[0] - 100 * LEGEND_STRIP) == 800  # the map's larger side
    names = [t.get_text() for t in renderer.legend.get_texts()]
    assert "u_safe (applied)" in names and "target, detected" in names
    assert any("robot i's share a of task m" in n for n in names)
    k, _, i = np.unravel_index(np.argmax(traj.alpha), traj.alpha.shape)  # robot i holds a share
    draw_recorded(renderer, traj, k)
    held = [
        f"\u03b1{chr(0x2080 + m)} {a:.2f}" for m, a in enumerate(traj.alpha[k, :, i]) if a >= 0.005
    ]
    assert held and renderer.labels[i].get_text() == " ".join([f"{i}:", *held])
    renderer.canvas.draw()
    boxes = [t.get_window_extent() for t in (*renderer.labels, *renderer.countdown)]
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1 :])
    renderer.close()


def test_gif_frames_are_bounded_and_reported(run, gif):
    from splitcbf_env.render import MAX_GIF_FRAMES, gif_frames

    _, traj, _ = run
    assert len(gif_frames(10 * MAX_GIF_FRAMES * 4)) == MAX_GIF_FRAMES
    assert list(gif_frames(len(traj.t))) == list(range(0, len(traj.t), 4))
    assert gif[1] == [1] * len(gif_frames(len(traj.t)))
