"""Frame renderer for the env and for `splitcbf simulate --gif`.

One matplotlib figure is built per renderer and its artists are updated in place for every frame
(no figure per frame, no growth over long episodes). Robots, task discs with deadline countdowns,
the shrinking safe-set circles (radius r_m + v (t_m - t)), obstacles at their current centres,
targets (grey once detected), the connectivity circle, each robot's alpha, a unicycle's heading
(a line from its centre to its rim), and u_nominal (grey arrow) against u_safe (black arrow) are
drawn.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from .config import Scenario
from .core.world import World
from .types import BoolArray, FloatArray

__all__ = ["Renderer", "write_gif"]


def _disc(ax: Any, center: Any, radius: float, **style: Any) -> Circle:
    """Add a circle patch to ``ax`` and return it."""
    circle = Circle(center, radius, **style)
    ax.add_patch(circle)
    return circle


class Renderer:
    """Draws frames of one scenario into a fixed figure."""

    def __init__(self, scenario: Scenario, size: int = 480, window: bool = False) -> None:
        """Build the figure and its artists once.

        ``window=True`` (render mode ``human``) shows the figure in a matplotlib window when an
        interactive backend is active; headless, frames are drawn off-screen only.
        """
        self.scenario = scenario
        backend = matplotlib.get_backend().lower()
        self.window = window and backend not in ("agg", "pdf", "svg", "ps", "cairo", "template")
        if self.window:
            import matplotlib.pyplot as plt

            self.fig = plt.figure(figsize=(size / 100, size / 100), dpi=100)
            plt.show(block=False)
            self.canvas: Any = self.fig.canvas  # the GUI's Agg-based canvas
        else:
            self.fig = Figure(figsize=(size / 100, size / 100), dpi=100)
            self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.02, 0.02, 0.96, 0.96))
        self.ax = ax
        self._v = max(r.v_max for r in scenario.robots)
        self._world = World.from_scenario(scenario)
        ends = self._world.obstacle_centers(np.array([scenario.horizon]))[0]
        pts = np.array(
            [r.position for r in scenario.robots]
            + [t.center for t in scenario.tasks]
            + [o.center for o in scenario.obstacles]
            + [t.position for t in scenario.targets]
            + [tuple(c) for c in ends]
        )
        margin = 60.0 + max(t.radius for t in scenario.tasks)
        ax.set_xlim(pts[:, 0].min() - margin, pts[:, 0].max() + margin)
        ax.set_ylim(pts[:, 1].min() - margin, pts[:, 1].max() + margin)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        if scenario.connectivity is not None:
            c = scenario.connectivity
            ax.add_patch(Circle(c.center, c.radius, fill=False, color="tab:blue", lw=0.6))
        self.obstacles: list[Circle] = [
            _disc(ax, obs.center, obs.radius, color="0.45") for obs in scenario.obstacles
        ]
        self.tasks: list[Circle] = [
            _disc(ax, t.center, t.radius, color="tab:green", alpha=0.25) for t in scenario.tasks
        ]
        self.safe: list[Circle] = [
            _disc(ax, t.center, t.radius, fill=False, ls="--", color="tab:green")
            for t in scenario.tasks
        ]
        self.countdown = [
            ax.text(*t.center, "", ha="center", va="center", fontsize=8) for t in scenario.tasks
        ]
        tp = np.array([t.position for t in scenario.targets]).reshape(-1, 2)
        self.targets = ax.scatter(tp[:, 0], tp[:, 1], marker="x", c="k", s=30)
        self.robots: list[Circle] = [
            _disc(ax, r.position, r.radius, color=f"C{i % 10}", alpha=0.8)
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
        arrow: dict[str, Any] = {"angles": "xy", "scale_units": "xy", "scale": 0.25, "width": 0.004}
        self.u_nom = ax.quiver(x0[:, 0], x0[:, 1], zeros, zeros, color="0.6", **arrow)
        self.u_safe = ax.quiver(x0[:, 0], x0[:, 1], zeros, zeros, color="k", **arrow)
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9)

    def frame(
        self,
        t: float,
        x: FloatArray,
        alpha: FloatArray,
        satisfied: BoolArray,
        detected: BoolArray,
        u_safe: FloatArray,
        u_nominal: FloatArray | None = None,
        heading: FloatArray | None = None,
    ) -> np.ndarray:
        """Draw one state and return it as an ``(H, W, 3)`` uint8 array.

        ``heading`` ``(N,)`` draws each unicycle's heading (omitted: none drawn).
        """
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
            self.safe[m].set_radius(task.radius + self._v * max(left, 0.0))
            self.safe[m].set_visible(not satisfied[m] and left >= 0)
            self.tasks[m].set_color("tab:blue" if satisfied[m] else "tab:green")
            self.countdown[m].set_text("done" if satisfied[m] else f"{left:.1f} s")
        if len(detected):
            self.targets.set_color(["0.75" if d else "k" for d in detected])
        for i, patch in enumerate(self.robots):
            patch.center = (float(x[i, 0]), float(x[i, 1]))
            share = ", ".join(f"{a:.2f}" for a in alpha[:, i])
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


def write_gif(scenario: Scenario, traj: object, path: Path, every: int = 4) -> Path:
    """Write an animation of a recorded trajectory (every ``every``-th step) as a GIF."""
    from PIL import Image

    renderer = Renderer(scenario)
    m, t_count = len(scenario.tasks), len(scenario.targets)
    frames = []
    x, alpha, u, times = traj.x, traj.alpha, traj.u, traj.t  # type: ignore[attr-defined]
    heading = traj.heading  # type: ignore[attr-defined]
    for k in range(0, len(times), every):
        done = np.zeros(m, dtype=bool) if k == 0 else np.all(alpha[k] == 0, axis=-1)
        rgb = renderer.frame(
            float(times[k]),
            x[k],
            alpha[k],
            done,
            np.zeros(t_count, bool),
            u[min(k, len(u) - 1)],
            heading=heading[k],
        )
        frames.append(Image.fromarray(rgb))
    renderer.close()
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=80, loop=0)
    return path
