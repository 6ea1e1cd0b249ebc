"""Frame renderer for the env and for `splitcbf simulate --gif`.

One matplotlib figure is built per renderer and its artists are updated in place for every frame
(no figure per frame, no growth over long episodes); off-screen, what never changes (the
connectivity circle, still obstacles, the legend) is drawn once and reused. The figure's aspect
ratio matches the drawn extent, so the axes fill the frame above the legend. Drawn: robots (one colour each, never
grey), task discs in one colour per task with their state ("12.3 s left", "done at 14.45 s", or
red "missed"), each task's shrinking safe-set circle (radius r_m + v (t_m - t), docs/model.md §2)
in the task's colour and labelled, obstacles at their current centres (dark grey, hatched), walls (thick dark grey),
targets (black crosses; grey diamonds once detected), the connectivity circle, a unicycle's
heading (a line from its centre to its rim), u_nominal (wide grey arrow) under u_safe (black
arrow), and a label per robot placed clear of the others: its index and its non-zero
coefficients ("2: α₁ 0.95" is robot 2 holding 0.95 of task 1, eq. 8). A legend names all of these.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.markers import MarkerStyle
from matplotlib.patches import Circle, Patch

from .config import Scenario
from .core.world import World
from .types import BoolArray, FloatArray

__all__ = [
    "CONNECTIVITY_STYLE",
    "DETECTED_STYLE",
    "MISSED_COLOR",
    "OBSTACLE_STYLE",
    "TARGET_STYLE",
    "WALL_STYLE",
    "Renderer",
    "draw_recorded",
    "draw_walls",
    "gif_frames",
    "legend_marker",
    "robot_colors",
    "task_colors",
    "write_gif",
]

MISSED_COLOR = "tab:red"
DETECTED_COLOR = "0.6"
OBSTACLE_STYLE: dict[str, Any] = {"facecolor": "0.3", "edgecolor": "k", "hatch": "///"}
WALL_STYLE: dict[str, Any] = {"color": "0.3", "lw": 3.0, "solid_capstyle": "butt"}
TARGET_STYLE: dict[str, Any] = {"marker": "x", "c": "k", "s": 30}  # scatter keywords
DETECTED_STYLE: dict[str, Any] = {"marker": "D", "c": DETECTED_COLOR, "s": 20}
CONNECTIVITY_STYLE: dict[str, Any] = {"color": "0.35", "ls": "-.", "lw": 0.8}  # not a robot hue
LEGEND_STRIP = 0.6  # inches below the map for the legend
MAX_LABELS = 40  # robots labelled in a frame; larger teams are drawn without labels
MAX_GIF_FRAMES = 300  # frames in a GIF; longer recordings are sampled more sparsely
_NON_INTERACTIVE = ("agg", "pdf", "svg", "ps", "cairo", "template", "pgf")
_ALPHA = "\u03b1"  # the coefficients' letter (eq. 8)
_SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")
_TAB20_NO_GREY = [i for i in (*range(0, 20, 2), *range(1, 20, 2)) if i not in (14, 15)]


def robot_colors(n: int) -> list[tuple[float, float, float, float]]:
    """``n`` robot colours without grey (obstacles are grey): tab20's 18 hues, then a hue wheel.

    The first seven are matplotlib's default cycle C0-C6, so small teams keep the usual colours.
    """
    if n <= len(_TAB20_NO_GREY):
        table = colormaps["tab20"].colors  # type: ignore[attr-defined]
        return [
            (float(table[i][0]), float(table[i][1]), float(table[i][2]), 1.0)
            for i in _TAB20_NO_GREY[:n]
        ]
    return [(r, g, b, a) for r, g, b, a in colormaps["hsv"](np.arange(n) / n).tolist()]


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


def draw_walls(ax: Any, scenario: Scenario, legend: dict[str, Any]) -> None:
    """The walls as thick dark-grey segments, and their legend entry."""
    for wall in scenario.walls:
        ax.plot(*zip(wall.start, wall.end, strict=True), **WALL_STYLE, zorder=2)
    if scenario.walls:
        legend["wall"] = Line2D([], [], **WALL_STYLE)


def _extent(scenario: Scenario, points: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """Lower-left and upper-right corners that hold every disc, target and extra point."""
    s = scenario
    discs = [(r.position, r.radius) for r in s.robots] + [(t.center, t.radius) for t in s.tasks]
    discs += [(o.center, o.radius) for o in s.obstacles] + [(p.position, 0.0) for p in s.targets]
    discs += [(end, 0.0) for w in s.walls for end in (w.start, w.end)]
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


def _marker_path(marker: str) -> Any:
    """A scatter marker's path in points, as ``scatter`` builds it."""
    style = MarkerStyle(marker)
    return style.get_path().transformed(style.get_transform())


def _shares(i: int, alpha: FloatArray) -> str:
    """Robot ``i``'s label: its index and its non-zero coefficients ("2: α₀ 0.05 α₂ 0.95")."""
    held = [
        f"{_ALPHA}{str(m).translate(_SUBSCRIPTS)} {a:.2f}"
        for m, a in enumerate(alpha)
        if a >= 0.005
    ]
    return " ".join([f"{i}:", *held]) if held else str(i)


def _overlaps(box: np.ndarray, taken: list[np.ndarray]) -> bool:
    """Whether pixel box ``(x0, y0, x1, y1)`` meets any box in ``taken``."""
    return any(box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3] for b in taken)


class Renderer:
    """Draws frames of one scenario into a fixed figure."""

    def __init__(
        self,
        scenario: Scenario,
        size: int = 800,
        window: bool = False,
        points: FloatArray | None = None,
    ) -> None:
        """Build the figure and its artists once.

        ``size`` is the map's larger side in pixels; the other follows the drawn extent (the
        scenario's discs and targets, plus ``points`` ``(..., 2)`` such as a recorded path), and
        the legend takes a strip of ``LEGEND_STRIP`` inches below the map.
        ``window=True`` (render mode ``human``) shows the figure in a matplotlib window; with a
        non-interactive backend (no display) it warns once and draws frames off-screen only.
        More than ``MAX_LABELS`` robots are drawn without labels (the legend says so).
        """
        self.scenario = scenario
        lo, hi = _extent(scenario, points)
        span = hi - lo
        ratio = float(np.clip(span[1] / span[0], 0.5, 2.0))
        width, height = (
            (size / 100, size / 100 * ratio) if ratio <= 1 else (size / 100 / ratio, size / 100)
        )
        figsize = (width, height + LEGEND_STRIP)  # the legend below the map, never over it
        backend = matplotlib.get_backend().lower()
        self.window = window and backend not in _NON_INTERACTIVE
        if window and not self.window:
            warnings.warn(
                f"render_mode='human' needs an interactive matplotlib backend and a display, but"
                f" the backend is {backend!r}: nothing is shown (frames are drawn off-screen);"
                " set MPLBACKEND (e.g. TkAgg) with a display, or use render_mode='rgb_array'",
                UserWarning,
                stacklevel=3,
            )
        if self.window:
            import matplotlib.pyplot as plt

            self.fig = plt.figure(figsize=figsize, dpi=100)
            plt.show(block=False)
            self.canvas: Any = self.fig.canvas  # the GUI's Agg-based canvas
        else:
            self.fig = Figure(figsize=figsize, dpi=100)
            self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.0, LEGEND_STRIP / figsize[1], 1.0, height / figsize[1]))
        self.ax = ax
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="datalim")  # grow the limits, never shrink the axes
        self._view_center = (lo + hi) / 2.0
        self._world = World.from_scenario(scenario)
        ax.set_xticks([])
        ax.set_yticks([])
        self._v = max(r.v_max for r in scenario.robots)
        legend: dict[str, Any] = {}
        if scenario.connectivity is not None:
            c = scenario.connectivity
            ax.add_patch(Circle(c.center, c.radius, fill=False, **CONNECTIVITY_STYLE))
            legend["connectivity region"] = Line2D([], [], **CONNECTIVITY_STYLE)
        self.obstacles: list[Circle] = [
            _disc(ax, obs.center, obs.radius, **OBSTACLE_STYLE) for obs in scenario.obstacles
        ]
        if scenario.obstacles:
            legend["obstacle"] = Patch(**OBSTACLE_STYLE)
        draw_walls(ax, scenario, legend)
        self.task_colors = task_colors(len(scenario.tasks))
        self.tasks: list[Circle] = []
        self.safe: list[Circle] = []
        self.safe_labels = []
        self.countdown = []
        for m, (t, color) in enumerate(zip(scenario.tasks, self.task_colors, strict=True)):
            self.tasks.append(_disc(ax, t.center, t.radius, color=color, alpha=0.3, lw=0))
            self.safe.append(_disc(ax, t.center, t.radius, fill=False, ls="--", color=color))
            label = ax.text(*t.center, f"safe set {m}", color=color, fontsize=7, clip_on=True)
            self.safe_labels.append(label)
            text = ax.text(*t.center, "", ha="center", va="center", fontsize=8, color="k")
            self.countdown.append(text)
        if scenario.tasks:
            legend["task m (red: missed), its safe set"] = (
                Patch(color=self.task_colors[0], alpha=0.3),
                Line2D([], [], color=self.task_colors[0], ls="--"),
            )
        tp = np.array([t.position for t in scenario.targets]).reshape(-1, 2)
        self.targets = ax.scatter(tp[:, 0], tp[:, 1], **TARGET_STYLE)
        self._target_paths = (
            _marker_path(TARGET_STYLE["marker"]),
            _marker_path(DETECTED_STYLE["marker"]),
        )
        if scenario.targets:
            legend["target"] = legend_marker(TARGET_STYLE)
            legend["target, detected"] = legend_marker(DETECTED_STYLE)
        n = len(scenario.robots)
        self._colors = robot_colors(n)
        x0 = np.array([r.position for r in scenario.robots])
        diameters = 2.0 * np.array([r.radius for r in scenario.robots])
        self._radii = diameters / 2.0
        self.robots = EllipseCollection(
            diameters,
            diameters,
            np.zeros(n),
            units="xy",
            offsets=x0,
            offset_transform=ax.transData,
            facecolors=self._colors,
            edgecolors=self._colors,
            alpha=0.85,
        )
        ax.add_collection(self.robots)
        labelled = n <= MAX_LABELS
        self.labels = [
            ax.text(*r.position, "", fontsize=8, ha="center", va="bottom", clip_on=True)
            for r in (scenario.robots if labelled else [])
        ]
        self._unicycles = [i for i, r in enumerate(scenario.robots) if r.is_unicycle]
        self.headings = LineCollection([], colors="k", lw=1.2)
        ax.add_collection(self.headings)
        zeros = np.zeros(n)
        arrow: dict[str, Any] = {"angles": "xy", "scale_units": "xy", "scale": 0.25, "zorder": 3}
        self.u_nom = ax.quiver(x0[:, 0], x0[:, 1], zeros, zeros, color="0.55", width=0.012, **arrow)
        self.u_safe = ax.quiver(x0[:, 0], x0[:, 1], zeros, zeros, color="k", width=0.004, **arrow)
        legend["u_safe (applied)"] = Line2D([], [], color="k", lw=1)
        legend["u_nominal (reference)"] = Line2D([], [], color="0.55", lw=4)
        if self._unicycles:
            legend["heading (unicycle)"] = Line2D([], [], color="k", lw=1.2)
        legend[
            f"label i: {_ALPHA}\u2098 a = robot i's share a of task m"
            if labelled
            else f"no robot labels ({n} robots)"
        ] = Line2D([], [], color="none")
        self.legend = self.fig.legend(
            list(legend.values()),
            list(legend),
            handler_map={tuple: HandlerTuple(ndivide=None)},
            loc="lower center",
            ncol=3,
            fontsize=7,
            frameon=False,
        )
        self.clock = ax.text(0.01, 0.99, "", transform=ax.transAxes, va="top", fontsize=9)
        moving = [p for p, o in zip(self.obstacles, scenario.obstacles, strict=True) if o.speed]
        changing: list[Any] = [
            *moving,
            *self.tasks,
            *self.safe,
            *self.safe_labels,
            *self.countdown,
            self.targets,
            self.robots,
            *self.labels,
            self.headings,
            self.u_nom,
            self.u_safe,
            self.clock,
        ]
        self._dynamic = [] if self.window else sorted(changing, key=lambda a: a.get_zorder())
        for a in self._dynamic:
            a.set_animated(True)
        self._background: Any = None

    def _on_circle(self, center: tuple[float, float], radius: float) -> tuple[float, float]:
        """The point of a circle nearest the view's centre (where its label stays in view)."""
        toward = self._view_center - np.asarray(center)
        dist = float(np.hypot(*toward))
        x, y = np.asarray(center) + radius * (toward / dist if dist > 0 else np.array([0.0, 1.0]))
        return float(x), float(y)

    def _place_labels(self, x: FloatArray, obstacles: FloatArray, texts: list[str]) -> None:
        """Put each robot's label above, below, right or left of it, clear of earlier labels,
        task countdowns, robots and obstacles (centres ``obstacles``).

        Boxes are estimated from the text length in pixels (no layout pass); a label that fits
        nowhere keeps the place above its robot; a robot far outside the frame has none.
        """
        to_px = self.ax.transData.transform
        em = float(self.labels[0].get_fontsize()) * self.fig.dpi / 72.0 if self.labels else 0.0
        s = self.scenario
        scale = float(to_px([1.0, 0.0])[0] - to_px([0.0, 0.0])[0])  # px per length unit
        centers = np.concatenate([np.reshape([t.center for t in s.tasks], (-1, 2)), obstacles, x])
        halves = np.concatenate(
            [
                np.tile([3.0 * em, em], (len(s.tasks), 1)),  # a task's two-line countdown
                np.reshape([(o.radius, o.radius) for o in s.obstacles], (-1, 2)) * scale,
                np.repeat(self._radii[:, None], 2, axis=1) * scale,
            ]
        )
        px = to_px(centers)
        taken = list(np.concatenate([px - halves, px + halves], axis=1))
        size = np.asarray(self.fig.bbox.size)
        for i, text in enumerate(texts):
            c = to_px(x[i])
            label = self.labels[i]
            shown = bool(np.all((c > -size) & (c < 2 * size)))  # near the frame (and finite)
            label.set_visible(shown)
            if not shown:
                continue
            r = self._radii[i] * scale
            w, h = 0.6 * em * len(text), 1.3 * em
            spots = {  # (box in px, ha, va)
                "above": (
                    np.r_[c[0] - w / 2, c[1] + r, c[0] + w / 2, c[1] + r + h],
                    "center",
                    "bottom",
                ),
                "below": (
                    np.r_[c[0] - w / 2, c[1] - r - h, c[0] + w / 2, c[1] - r],
                    "center",
                    "top",
                ),
                "right": (
                    np.r_[c[0] + r, c[1] - h / 2, c[0] + r + w, c[1] + h / 2],
                    "left",
                    "center",
                ),
                "left": (
                    np.r_[c[0] - r - w, c[1] - h / 2, c[0] - r, c[1] + h / 2],
                    "right",
                    "center",
                ),
            }
            box, ha, va = next(
                (s for s in spots.values() if not _overlaps(s[0], taken)), spots["above"]
            )
            taken.append(box)
            anchor = {"center": (box[0] + box[2]) / 2, "left": box[0], "right": box[2]}[ha]
            level = {"bottom": box[1], "top": box[3], "center": (box[1] + box[3]) / 2}[va]
            at_x, at_y = self.ax.transData.inverted().transform((anchor, level))
            label.set_position((float(at_x), float(at_y)))
            label.set(horizontalalignment=ha, verticalalignment=va)
            label.set_text(text)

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
        targets: FloatArray | None = None,
    ) -> np.ndarray:
        """Draw one state and return it as an ``(H, W, 3)`` uint8 array.

        ``missed`` defaults to the rule of docs/model.md §8 (unsatisfied once t > t_m);
        ``satisfied_at`` (s, per task) adds the time to "done"; ``u_nominal`` ``None`` draws the
        nominal arrow equal to ``u_safe``; ``heading`` ``(N,)`` draws each unicycle's heading
        (omitted: none drawn); ``failed`` ``(N,)`` marks failed robots (dashed black rim, "failed"
        in the label); ``targets`` ``(T, 2)``: where the targets are (a random layout, docs/model.md
        §9.5; the scenario's if omitted).
        """
        deadlines = np.array([task.deadline for task in self.scenario.tasks])
        if missed is None:
            missed = ~np.asarray(satisfied) & (t > deadlines)
        centres = self._world.obstacle_centers(np.array([t]))[0]
        for k, patch in enumerate(self.obstacles):
            patch.center = (float(centres[k, 0]), float(centres[k, 1]))
        if heading is not None and self._unicycles:
            u = np.array(self._unicycles)
            tips = x[u] + self._radii[u, None] * np.stack(
                [np.cos(heading[u]), np.sin(heading[u])], -1
            )
            self.headings.set_segments(list(np.stack([x[u], tips], axis=1)))
        else:
            self.headings.set_segments([])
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
        if targets is not None and len(targets):
            self.targets.set_offsets(np.asarray(targets, dtype=np.float64))
        if len(detected):
            found = np.asarray(detected, dtype=bool)
            self.targets.set_color([DETECTED_COLOR if d else "k" for d in found])
            self.targets.set_paths([self._target_paths[int(d)] for d in found])
        down = np.zeros(len(x), dtype=bool) if failed is None else np.asarray(failed, dtype=bool)
        self.robots.set_offsets(x)
        self.robots.set_edgecolor(
            [(0, 0, 0, 1) if d else c for d, c in zip(down, self._colors, strict=True)]
        )
        self.robots.set_linestyle(["--" if d else "-" for d in down])
        self.robots.set_linewidth(np.where(down, 2.0, 1.0).tolist())
        if self.labels:
            self._place_labels(
                x,
                centres,
                [f"{i}: failed" if down[i] else _shares(i, alpha[:, i]) for i in range(len(x))],
            )
        self.u_safe.set_offsets(x)
        self.u_safe.set_UVC(u_safe[:, 0], u_safe[:, 1])
        self.u_nom.set_offsets(x)
        nominal = u_safe if u_nominal is None else u_nominal
        self.u_nom.set_UVC(nominal[:, 0], nominal[:, 1])
        self.clock.set_text(f"t = {t:.2f} s")
        self._draw()
        frame = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self.window:
            self.canvas.flush_events()
        return frame

    def _draw(self) -> None:
        """Off-screen, draw the still background once, then only the changing artists over it."""
        if self._background is None or self.window:
            self.canvas.draw()
            self._background = None if self.window else self.canvas.copy_from_bbox(self.fig.bbox)
        else:
            self.canvas.restore_region(self._background)
        for artist in self._dynamic:
            self.ax.draw_artist(artist)

    def close(self) -> None:
        """Release the figure (and close its window)."""
        if self.window:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
        self.fig.clear()


def legend_marker(style: dict[str, Any]) -> Line2D:
    """A legend entry for a scatter style (``TARGET_STYLE``, ``DETECTED_STYLE``)."""
    return Line2D([], [], ls="", marker=style["marker"], color=style["c"], ms=np.sqrt(style["s"]))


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


def write_gif(
    scenario: Scenario,
    traj: Any,
    path: Path,
    every: int = 4,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Write an animation of a recorded trajectory (every ``every``-th state) as a GIF.

    At most ``MAX_GIF_FRAMES`` frames: a longer recording is sampled more sparsely, with a
    warning saying so. ``progress`` is called with 1 after each frame (a progress bar's
    ``update``); :func:`gif_frames` gives their number.
    """
    from PIL import Image

    states = gif_frames(len(traj.t), every)
    if len(states) < len(range(0, len(traj.t), every)):
        warnings.warn(
            f"{path.name}: {len(states)} frames, every {states[1] - states[0]}th state"
            f" (at most {MAX_GIF_FRAMES} frames)",
            UserWarning,
            stacklevel=2,
        )
    renderer = Renderer(scenario, points=traj.x)
    frames = []
    for k in states:
        rgb = Image.fromarray(draw_recorded(renderer, traj, k))  # flat colours: no dithering
        frames.append(rgb.quantize(256, Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE))
        if progress is not None:
            progress(1)
    renderer.close()
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=80, loop=0)
    return path


def gif_frames(states: int, every: int = 4) -> range:
    """The recorded states :func:`write_gif` draws: every ``every``-th, at most ``MAX_GIF_FRAMES``."""
    return range(0, states, max(every, -(-states // MAX_GIF_FRAMES)))
