"""Frame renderer for the env and for `splitcbf simulate --gif`.

One matplotlib figure is built per renderer and its artists are updated in place for every frame
(no figure per frame, no growth over long episodes). The figure's aspect ratio matches the drawn
extent, so the axes fill the frame. Drawn: robots (one colour each, never grey), task discs in one
colour per task with their state ("12.3 s left", "done at 14.45 s", or red "missed"), each task's
shrinking safe-set circle (radius r_m + v (t_m - t), docs/model.md §2) in the task's colour and
labelled, obstacles at their current centres (dark grey, hatched), targets (black crosses, light grey once detected), the
connectivity circle, a unicycle's heading (a line from its centre to its rim), each robot's coefficients alpha, and u_nominal (wide grey arrow) under
u_safe (black arrow).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from .config import Scenario
from .core.world import World
from .types import BoolArray, FloatArray

__all__ = ["Renderer", "draw_recorded", "robot_colors", "task_colors", "write_gif"]

MISSED_COLOR = "tab:red"
DETECTED_COLOR = "0.75"
OBSTACLE_STYLE: dict[str, Any] = {"facecolor": "0.3", "edgecolor": "k", "hatch": "///"}
_TAB20_NO_GREY = [i for i in (*range(0, 20, 2), *range(1, 20, 2)) if i not in (14, 15)]


def robot_colors(n: int) -> list[tuple[float, ...]]:
    """``n`` robot colours without grey (obstacles are grey): tab20's 18 hues, then a hue wheel.

    The first seven are matplotlib's default cycle C0-C6, so small teams keep the usual colours.
    """
    if n <= len(_TAB20_NO_GREY):
        table = colormaps["tab20"].colors  # type: ignore[attr-defined]
        return [tuple(table[i]) for i in _TAB20_NO_GREY[:n]]
    return [tuple(c) for c in colormaps["hsv"](np.arange(n) / n)]


def task_colors(m: int) -> list[tuple[float, float, float]]:
    """``m`` task colours (Dark2 without its grey, cycled), distinct from the red of a miss."""
    table = colormaps["Dark2"].colors  # type: ignore[attr-defined]
    usable = [table[i] for i in (0, 2, 4, 5, 6, 1, 3)]
    return [to_rgb(usable[j % len(usable)]) for j in range(m)]


def _disc(ax: Any, center: Any, radius: float, **style: Any) -> Circle:
    """Add a circle patch to ``ax`` and return it."""
    circle = Circle(center, radius, **style)
    ax.add_patch(circle)
    return circle


def _extent(scenario: Scenario, points: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """Lower-left and upper-right corners that hold every disc, target and extra point."""
    s = scenario
    discs = [(r.position, r.radius) for r in s.robots] + [(t.center, t.radius) for t in s.tasks]
    discs += [(o.center, o.radius) for o in s.obstacles] + [(p.position, 0.0) for p in s.targets]
    discs += [
        (tuple(np.add(o.center, np.multiply(o.velocity, s.horizon))), o.radius) for o in s.obstacles
    ]
    if points is not None:
        pad = max(r.radius for r in s.robots)
        discs += [(tuple(p), pad) for p in np.asarray(points).reshape(-1, 2)]
    centers = np.array([c for c, _ in discs])
    radii = np.array([r for _, r in discs])[:, None]
    lo, hi = np.min(centers - radii, axis=0), np.max(centers + radii, axis=0)
    margin = 0.05 * float(np.max(hi - lo)) + 10.0  # room for the labels above the robots
    return lo - margin, hi + margin


class Renderer:
    """Draws frames of one scenario into a fixed figure."""

    def __init__(
        self,
        scenario: Scenario,
        size: int = 480,
        window: bool = False,
        points: FloatArray | None = None,
    ) -> None:
        """Build the figure and its artists once.

        ``size`` is the frame's larger side in pixels; the other follows the drawn extent (the
        scenario's discs and targets, plus ``points`` ``(..., 2)`` such as a recorded path).
        ``window=True`` (render mode ``human``) shows the figure in a matplotlib window when an
        interactive backend is active; headless, frames are drawn off-screen only.
        """
        self.scenario = scenario
        lo, hi = _extent(scenario, points)
        span = hi - lo
        ratio = float(np.clip(span[1] / span[0], 0.5, 2.0))
        figsize = (
            (size / 100, size / 100 * ratio) if ratio <= 1 else (size / 100 / ratio, size / 100)
        )
        backend = matplotlib.get_backend().lower()
        self.window = window and backend not in ("agg", "pdf", "svg", "ps", "cairo", "template")
        if self.window:
            import matplotlib.pyplot as plt

            self.fig = plt.figure(figsize=figsize, dpi=100)
            plt.show(block=False)
            self.canvas: Any = self.fig.canvas  # the GUI's Agg-based canvas
        else:
            self.fig = Figure(figsize=figsize, dpi=100)
            self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        self.ax = ax
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="datalim")  # grow the limits, never shrink the axes
        self._view_center = (lo + hi) / 2.0
        self._world = World.from_scenario(scenario)
        ax.set_xticks([])
        ax.set_yticks([])
        self._v = max(r.v_max for r in scenario.robots)
        if scenario.connectivity is not None:
            c = scenario.connectivity
            ax.add_patch(Circle(c.center, c.radius, fill=False, color="tab:blue", lw=0.6))
        self.obstacles: list[Circle] = [
            _disc(ax, obs.center, obs.radius, **OBSTACLE_STYLE) for obs in scenario.obstacles
        ]
        self.task_colors = task_colors(len(scenario.tasks))
        self.tasks: list[Circle] = []
        self.safe: list[Circle] = []
        self.safe_labels = []
        self.countdown = []
        for m, (t, color) in enumerate(zip(scenario.tasks, self.task_colors, strict=True)):
            self.tasks.append(_disc(ax, t.center, t.radius, color=color, alpha=0.3, lw=0))
            self.safe.append(_disc(ax, t.center, t.radius, fill=False, ls="--", color=color))
            label = ax.text(*t.center, f"safe set {m}", color=color, fontsize=6, clip_on=True)
            self.safe_labels.append(label)
            text = ax.text(*t.center, "", ha="center", va="center", fontsize=7, color="k")
            self.countdown.append(text)
        tp = np.array([t.position for t in scenario.targets]).reshape(-1, 2)
        self.targets = ax.scatter(tp[:, 0], tp[:, 1], marker="x", c="k", s=30)
        colors = robot_colors(len(scenario.robots))
        self.robots: list[Circle] = [
            _disc(ax, r.position, r.radius, color=colors[i], alpha=0.85)
            for i, r in enumerate(scenario.robots)
        ]
        self.labels = [
            ax.text(*r.position, "", fontsize=7, ha="center", va="bottom") for r in scenario.robots
        ]
        self.headings = {
            i: ax.plot([], [], color="k", lw=1.2)[0]
            for i, r in enumerate(scenario.robots)
            if r.is_unicycle
        }
        x0 = np.array([r.position for r in scenario.robots])
        zeros = np.zeros(len(x0))
        arrow: dict[str, Any] = {"angles": "xy", "scale_units": "xy", "scale": 0.25, "zorder": 3}
        self.u_nom = ax.quiver(x0[:, 0], x0[:, 1], zeros, zeros, color="0.55", width=0.012, **arrow)
        self.u_safe = ax.quiver(x0[:, 0], x0[:, 1], zeros, zeros, color="k", width=0.004, **arrow)
        self.clock = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", fontsize=8)
        ax.text(
            0.99,
            0.01,
            "black: u_safe, grey: u_nominal",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=6,
            color="0.35",
        )

    def _on_circle(self, center: tuple[float, float], radius: float) -> tuple[float, float]:
        """The point of a circle nearest the view's centre (where its label stays in view)."""
        toward = self._view_center - np.asarray(center)
        dist = float(np.hypot(*toward))
        x, y = np.asarray(center) + radius * (toward / dist if dist > 0 else np.array([0.0, 1.0]))
        return float(x), float(y)

    def frame(
        self,
        t: float,
        x: FloatArray,
        alpha: FloatArray,
        satisfied: BoolArray,
        detected: BoolArray,
        u_safe: FloatArray,
        u_nominal: FloatArray | None = None,
        missed: BoolArray | None = None,
        satisfied_at: FloatArray | None = None,
        heading: FloatArray | None = None,
        failed: BoolArray | None = None,
    ) -> np.ndarray:
        """Draw one state and return it as an ``(H, W, 3)`` uint8 array.

        ``missed`` defaults to the rule of docs/model.md §8 (unsatisfied once t > t_m);
        ``satisfied_at`` (s, per task) adds the time to "done"; ``u_nominal`` ``None`` draws the
        nominal arrow equal to ``u_safe``; ``heading`` ``(N,)`` draws each unicycle's heading
        (omitted: none drawn); ``failed`` ``(N,)`` marks failed robots (dashed black rim, "failed"
        in the label).
        """
        deadlines = np.array([task.deadline for task in self.scenario.tasks])
        if missed is None:
            missed = ~np.asarray(satisfied) & (t > deadlines)
        centres = self._world.obstacle_centers(np.array([t]))[0]
        for k, patch in enumerate(self.obstacles):
            patch.center = (float(centres[k, 0]), float(centres[k, 1]))
        for i, line in self.headings.items():
            line.set_visible(heading is not None)
            if heading is not None:
                reach = self.robots[i].radius
                tip = x[i] + reach * np.array([np.cos(heading[i]), np.sin(heading[i])])
                line.set_data([x[i, 0], tip[0]], [x[i, 1], tip[1]])
        for m, task in enumerate(self.scenario.tasks):
            left = task.deadline - t
            radius = task.radius + self._v * max(left, 0.0)
            pending = not (satisfied[m] or missed[m])
            self.safe[m].set_radius(radius)
            self.safe[m].set_visible(pending)
            self.safe_labels[m].set_position(self._on_circle(task.center, radius))
            self.safe_labels[m].set_visible(pending)
            self.tasks[m].set_color(MISSED_COLOR if missed[m] else self.task_colors[m])
            self.tasks[m].set_alpha(0.3 if pending else 0.55)
            if missed[m]:
                state = "missed"
            elif satisfied[m]:
                when = None if satisfied_at is None else satisfied_at[m]
                state = "done" if when is None or np.isnan(when) else f"done at {when:.2f} s"
            else:
                state = f"{left:.1f} s left"
            self.countdown[m].set_text(f"task {m}\n{state}")
        if len(detected):
            self.targets.set_color([DETECTED_COLOR if d else "k" for d in detected])
        for i, patch in enumerate(self.robots):
            patch.center = (float(x[i, 0]), float(x[i, 1]))
            down = failed is not None and bool(failed[i])
            patch.set_edgecolor("k" if down else patch.get_facecolor())
            patch.set_linestyle("--" if down else "-")
            patch.set_linewidth(2.0 if down else 1.0)
            share = "failed" if down else ", ".join(f"{a:.2f}" for a in alpha[:, i])
            self.labels[i].set_position((x[i, 0], x[i, 1] + patch.radius + 2))
            self.labels[i].set_text(f"{i}: {share}")
        self.u_safe.set_offsets(x)
        self.u_safe.set_UVC(u_safe[:, 0], u_safe[:, 1])
        self.u_nom.set_offsets(x)
        nominal = u_safe if u_nominal is None else u_nominal
        self.u_nom.set_UVC(nominal[:, 0], nominal[:, 1])
        self.clock.set_text(f"t = {t:.2f} s")
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self.window:
            self.canvas.flush_events()
        return frame

    def close(self) -> None:
        """Release the figure (and close its window)."""
        if self.window:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig.clear()


def draw_recorded(renderer: Renderer, traj: Any, k: int) -> np.ndarray:
    """Draw recorded state ``k`` of a :class:`~splitcbf_env.simulate.Trajectory`."""
    sat = traj.satisfied
    first = np.argmax(sat, axis=0)
    at = np.where(np.any(sat, axis=0), traj.t[first], np.nan)
    step = min(k, len(traj.u) - 1)
    return renderer.frame(
        float(traj.t[k]),
        traj.x[k],
        traj.alpha[k],
        sat[k],
        traj.detected[k],
        traj.u[step],
        traj.u_nominal[step],
        traj.missed[k],
        at,
        heading=traj.heading[k],
        failed=traj.failed[k],
    )


def write_gif(scenario: Scenario, traj: Any, path: Path, every: int = 4) -> Path:
    """Write an animation of a recorded trajectory (every ``every``-th state) as a GIF."""
    from PIL import Image

    renderer = Renderer(scenario, points=traj.x)
    frames = [
        Image.fromarray(draw_recorded(renderer, traj, k)) for k in range(0, len(traj.t), every)
    ]
    renderer.close()
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=80, loop=0)
    return path
