"""Paper-style figures (Fig. 1-3): trajectories with task and safe-set circles, alpha and h.

A robot failure (docs/model.md §9.1) is marked by a cross at the failure position in the
trajectory plot and by a vertical line in the robot's colour in the per-task plots. A missed
task is drawn red and labelled "missed" in both; a met one gives its time.

The figures stay cheap for any team size and any value: every robot's path is one collection
decimated to at most ``MAX_POINTS`` vertices, the legend names at most ``MAX_LEGEND_ROBOTS``
robots and the per-task figures show at most ``MAX_PANELS`` tasks; non-finite values are not
drawn, nor circles that cannot be seen (one that encloses the whole view). Whatever is left out
is said in a :class:`FigureWarning`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.legend_handler import HandlerTuple
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from .config import Scenario
from .render import (
    CONNECTIVITY_STYLE,
    DETECTED_STYLE,
    MISSED_COLOR,
    OBSTACLE_STYLE,
    TARGET_STYLE,
    draw_walls,
    legend_marker,
    robot_colors,
    task_colors,
)
from .simulate import Trajectory

__all__ = [
    "FigureWarning",
    "plot_all",
    "plot_barriers",
    "plot_coefficients",
    "plot_trajectories",
]


HEADING_EVERY = 2.0  # s between heading arrows on a unicycle's path
MAX_POINTS = 200_000  # path vertices per figure (panel), all robots together
MAX_LEGEND_ROBOTS = 8  # robots named in a legend
MAX_ANNOTATED = 8  # failures and tasks labelled in the trajectory plot
MAX_PANELS = 6  # tasks shown in the per-task figures
MAX_HEADINGS = 2_000
SAFE_SET_RINGS: dict[float, dict[str, Any]] = {  # fraction of t_m: style of the safe set then
    0.0: {"ls": "--", "lw": 0.9},
    0.5: {"ls": ":", "lw": 0.8, "alpha": 0.6},
}  # heading arrows in the trajectory plot


class FigureWarning(UserWarning):
    """A figure was written without some of its content (too much of it, or not drawable)."""


def _report(path: Path, notes: list[str]) -> None:
    """Warn once per figure with everything that was left out of it."""
    if notes:
        warnings.warn(f"{path.name}: {'; '.join(notes)}", FigureWarning, stacklevel=3)


def _new_figure(size: tuple[float, float]) -> Figure:
    """A figure off pyplot (no global backend, no window, no figure registry)."""
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig


def _stride(steps: int, series: int) -> int:
    """Keep every k-th state so that ``series`` paths hold at most ``MAX_POINTS`` vertices."""
    return max(1, math.ceil(steps * series / MAX_POINTS))


def _states(steps: int, stride: int) -> np.ndarray:
    """State indices 0, k, 2k, ... and always the last one."""
    return np.unique(np.r_[np.arange(0, steps, stride), steps - 1])


def _finite(values: np.ndarray) -> np.ndarray:
    """``values`` as floats with every non-finite entry NaN (matplotlib leaves NaN out)."""
    out = np.array(values, dtype=np.float64)
    out[~np.isfinite(out)] = np.nan
    return out


def _visible(center: Sequence[float], radius: float, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Whether a circle's outline crosses the view [lo, hi] (not outside it, not enclosing it)."""
    c = np.asarray(center, dtype=np.float64)
    if not (np.all(np.isfinite(c)) and math.isfinite(radius)):
        return False
    near = float(np.hypot(*(np.clip(c, lo, hi) - c)))
    far = float(np.hypot(*np.maximum(np.abs(lo - c), np.abs(hi - c))))
    return near <= radius <= far


def _listed(items: list[int], most: int = 8) -> str:
    """``0, 1, 2`` or, for more than ``most`` items, ``0, 1, ... (12 in all)``."""
    shown = ", ".join(map(str, items[:most]))
    return shown if len(items) <= most else f"{shown}, ... ({len(items)} in all)"


def _view(scenario: Scenario, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """The plotted region: every finite path point, obstacle centre and wall end, padded, and
    [0, 500]²."""
    ends = np.reshape([e for w in scenario.walls for e in (w.start, w.end)], (-1, 2))
    pts = np.concatenate([traj.x.reshape(-1, 2), traj.obstacles.reshape(-1, 2), ends])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return np.zeros(2), np.full(2, 500.0)
    return np.minimum(pts.min(0) - 80, 0.0), np.maximum(pts.max(0) + 80, 500.0)


def _obstacles(ax: Axes, scenario: Scenario, traj: Trajectory, handles: dict[str, Any]) -> None:
    """Still obstacles as grey discs; a moving one at its start (pale) and end, with its path."""
    for k, obs in enumerate(scenario.obstacles):
        start, end = traj.obstacles[0, k], traj.obstacles[-1, k]
        ax.add_patch(Circle(end, obs.radius, **OBSTACLE_STYLE))
        handles["obstacle"] = Patch(**OBSTACLE_STYLE)
        if obs.speed == 0.0:
            continue
        ax.add_patch(Circle(start, obs.radius, **OBSTACLE_STYLE, alpha=0.3))
        ax.annotate(
            "", end, start, arrowprops={"arrowstyle": "->", "color": "0.35", "ls": "--"}, zorder=1
        )
        handles["moving obstacle at t=0 (pale), its path"] = Patch(**OBSTACLE_STYLE, alpha=0.3)


def _headings(ax: Axes, scenario: Scenario, traj: Trajectory, colors: list[Any]) -> int:
    """Arrows along each unicycle's heading at the start, every few seconds and at the end.

    Returns how many unicycles were left out to keep at most ``MAX_HEADINGS`` arrows.
    """
    unicycles = [i for i, r in enumerate(scenario.robots) if r.is_unicycle]
    every = max(1, round(HEADING_EVERY / scenario.dt))
    k = _states(len(traj.t), every)
    shown = unicycles[: max(1, MAX_HEADINGS // len(k))]
    if not shown:
        return 0
    idx = np.array(shown)
    length = np.array([scenario.robots[i].radius for i in shown])
    theta = traj.heading[k][:, idx]
    ax.quiver(
        traj.x[k][:, idx, 0],
        traj.x[k][:, idx, 1],
        length * np.cos(theta),
        length * np.sin(theta),
        color=np.tile([colors[i] for i in shown], (len(k), 1)),
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.004,
        zorder=3,
    )
    return len(unicycles) - len(shown)


def _discs(
    ax: Axes, centers: np.ndarray, radii: np.ndarray, colors: list[Any], filled: bool
) -> None:
    """Robot-sized discs (data units) as one collection; non-finite centres left out."""
    ok = np.all(np.isfinite(centers), axis=1)
    d = 2.0 * radii[ok]
    ax.add_collection(
        EllipseCollection(
            d,
            d,
            np.zeros(len(d)),
            units="xy",
            offsets=centers[ok],
            offset_transform=ax.transData,
            facecolors=[c for c, keep in zip(colors, ok, strict=True) if keep]
            if filled
            else "none",
            edgecolors=[c for c, keep in zip(colors, ok, strict=True) if keep],
            alpha=0.6 if filled else 1.0,
            zorder=1.5,  # under the paths
        )
    )


def _robot_legend(handles: dict[str, Any], colors: list[Any], notes: list[str]) -> None:
    """Name the first ``MAX_LEGEND_ROBOTS`` robots; say how many more are drawn."""
    for i, color in enumerate(colors[:MAX_LEGEND_ROBOTS]):
        handles[f"robot {i}"] = Line2D([], [], color=color, lw=1.5)
    more = len(colors) - MAX_LEGEND_ROBOTS
    if more > 0:
        handles[f"... {more} more robots"] = Line2D([], [], color="none")
        notes.append(f"the legend names {MAX_LEGEND_ROBOTS} of {len(colors)} robots")


def _outcomes(traj: Trajectory) -> list[str]:
    """Per task, its outcome at the end of the recording: "missed", "met at 14.45 s" or ""."""
    met = np.any(traj.satisfied, axis=0)
    first = np.argmax(traj.satisfied, axis=0)
    return [
        "missed" if traj.missed[-1, m] else f"met at {traj.t[first[m]]:.2f} s" if met[m] else ""
        for m in range(traj.satisfied.shape[1])
    ]


def _warnings(summary: dict[str, Any] | None, m: int) -> list[float | None]:
    """Per task, the first early-warning time from ``summary.json`` (None: none or no summary)."""
    if summary is None:
        return [None] * m
    return [task.get("warning_at") for task in summary["tasks"]]


def plot_trajectories(
    scenario: Scenario, traj: Trajectory, path: Path, summary: dict[str, Any] | None = None
) -> None:
    """Robot paths, task discs, the safe-set circle at t = 0 and half-way, obstacles, targets.

    Start (hollow) and end (filled) discs, targets (crosses; detected ones as grey diamonds),
    each task's colour, its outcome (a missed task red, with ``summary``'s early-warning time),
    obstacles (moving ones at their start, pale, with their path), walls, the connectivity circle,
    unicycle headings (arrows every ``HEADING_EVERY`` s) and failures (crosses) are named in the
    legend beside the axes.
    """
    notes: list[str] = []
    handles: dict[str, Any] = {}
    fig = _new_figure((9.2, 6.4))
    ax = fig.add_axes((0.065, 0.07, 0.6, 0.86))
    lo, hi = _view(scenario, traj)
    n = len(scenario.robots)
    colors = robot_colors(n)
    stride = _stride(len(traj.t), n)
    k = _states(len(traj.t), stride)
    x = _finite(traj.x)
    if stride > 1:
        notes.append(f"paths drawn through every {stride}th state")
    if not np.all(np.isfinite(traj.x)):
        notes.append("non-finite positions not drawn")
    ax.add_collection(LineCollection(x[k].transpose(1, 0, 2), colors=colors, lw=1.5, zorder=2))
    _robot_legend(handles, colors, notes)
    radii = np.array([r.radius for r in scenario.robots])
    _discs(ax, x[0], radii, colors, filled=False)
    _discs(ax, x[-1], radii, colors, filled=True)
    handles["start"] = Line2D([], [], ls="", marker="o", mfc="none", mec="k", ms=8)
    handles["end"] = Line2D([], [], ls="", marker="o", mfc="0.5", mec="0.5", alpha=0.6, ms=8)
    if _headings(ax, scenario, traj, colors):
        notes.append("headings drawn for the first unicycles only")
    if any(r.is_unicycle for r in scenario.robots):
        handles["heading (unicycle, every 2 s)"] = Line2D([], [], ls="", marker=r"$\rightarrow$")

    v = max(r.v_max for r in scenario.robots)
    outcome = _outcomes(traj)
    warned = _warnings(summary, len(scenario.tasks))
    unseen: dict[str, list[int]] = {"discs": [], "safe sets": []}
    for m, (task, color) in enumerate(
        zip(scenario.tasks, task_colors(len(scenario.tasks)), strict=True)
    ):
        missed = outcome[m] == "missed"
        edge = MISSED_COLOR if missed else color
        if _visible(task.center, task.radius, lo, hi):
            ax.add_patch(Circle(task.center, task.radius, fc=color, ec=edge, alpha=0.3, lw=0))
            ax.add_patch(
                Circle(task.center, task.radius, fill=False, ec=edge, lw=2 if missed else 0)
            )
        if not _visible(task.center, task.radius, lo, hi):
            unseen["discs"].append(m)
        rings = []
        for frac, style in SAFE_SET_RINGS.items():
            radius = task.radius + v * task.deadline * (1.0 - frac)
            if _visible(task.center, radius, lo, hi):
                ax.add_patch(Circle(task.center, radius, fill=False, color=color, **style))
                rings.append(frac)
        if not rings:
            unseen["safe sets"].append(m)
        if m >= MAX_ANNOTATED:
            continue
        label = [f"task {m}", f"$t_m$={task.deadline:g} s"]
        label += [outcome[m]] if outcome[m] else []
        label += [] if warned[m] is None else [f"warned at {warned[m]:g} s"]
        ax.annotate(
            "\n".join(label),
            task.center,
            ha="center",
            va="center",
            fontsize=8,
            color=MISSED_COLOR if missed else "k",
            fontweight="bold" if missed else "normal",
            annotation_clip=True,
        )
        state = f", {outcome[m]}" if outcome[m] else ""
        handles[f"task {m}{state}"] = (
            Patch(fc=color, alpha=0.3, ec=edge, lw=2 if missed else 0),
            Line2D([], [], color=color, ls="--"),
        )
    for what, tasks in unseen.items():
        if tasks:
            notes.append(
                f"the {what} of tasks {_listed(tasks)} not drawn (outside or around the view)"
            )
    if len(scenario.tasks) > MAX_ANNOTATED:
        notes.append(f"{MAX_ANNOTATED} of {len(scenario.tasks)} tasks labelled")
    if scenario.tasks:
        handles["safe set at t=0 (task's colour)"] = Line2D(
            [], [], color="0.3", **SAFE_SET_RINGS[0.0]
        )
        handles["safe set at t=t_m/2"] = Line2D([], [], color="0.3", **SAFE_SET_RINGS[0.5])
    _obstacles(ax, scenario, traj, handles)
    draw_walls(ax, scenario, handles)
    if scenario.targets:
        tp = np.array([t.position for t in scenario.targets], dtype=np.float64)
        found = traj.detected[-1].astype(bool)
        ax.scatter(tp[~found, 0], tp[~found, 1], **TARGET_STYLE, zorder=3)
        ax.scatter(tp[found, 0], tp[found, 1], **DETECTED_STYLE, zorder=3)
        handles["target, undetected"] = legend_marker(TARGET_STYLE)
        handles["target, detected"] = legend_marker(DETECTED_STYLE)
    conn = scenario.connectivity
    if conn is not None:
        seen = _visible(conn.center, conn.radius, lo, hi)
        if seen:
            ax.add_patch(Circle(conn.center, conn.radius, fill=False, **CONNECTIVITY_STYLE))
        where = "" if seen else " (around the view)"
        handles[f"connectivity region{where}"] = Line2D([], [], **CONNECTIVITY_STYLE)
    _failures(ax, traj, handles, notes)
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_title(f"{scenario.name}: trajectories")
    ax.legend(
        list(handles.values()),
        list(handles),
        handler_map={tuple: HandlerTuple(ndivide=None)},
        fontsize=7,
        loc="upper left",
        bbox_to_anchor=(1.02, 1.0),
        borderaxespad=0.0,
    )
    _report(path, notes)
    fig.savefig(path, dpi=110)


def _failures(ax: Axes, traj: Trajectory, handles: dict[str, Any], notes: list[str]) -> None:
    """A cross where each robot failed; the first ``MAX_ANNOTATED`` failures labelled."""
    failed = [(i, at) for i, at in enumerate(traj.failed_at()) if at is not None]
    if not failed:
        return
    where = np.array([traj.x[int(np.searchsorted(traj.t, at)), i] for i, at in failed])
    ax.plot(where[:, 0], where[:, 1], "x", color="k", ms=12, mew=2.5, ls="", zorder=4)
    for (i, at), p in zip(failed[:MAX_ANNOTATED], where, strict=False):
        ax.annotate(
            f"robot {i} failed at {at:g} s",
            p,
            xytext=(8, 8),
            textcoords="offset points",
            fontsize=8,
            annotation_clip=True,
        )
    handles["robot failure"] = Line2D([], [], ls="", marker="x", color="k", ms=9, mew=2)
    if len(failed) > MAX_ANNOTATED:
        notes.append(f"{MAX_ANNOTATED} of {len(failed)} failures labelled")


def _per_task(
    scenario: Scenario,
    traj: Trajectory,
    values: str,
    path: Path,
    ylabel: str,
    summary: dict[str, Any] | None,
) -> None:
    notes: list[str] = []
    data = _finite(getattr(traj, values))
    if not np.all(np.isfinite(getattr(traj, values))):
        notes.append("non-finite values not drawn")
    n_tasks, n = data.shape[1], data.shape[2]
    m = min(n_tasks, MAX_PANELS)
    if n_tasks > m:
        notes.append(f"tasks 0-{m - 1} of {n_tasks} shown")
    fig = _new_figure((8.0, 2.6 * m))
    axes = fig.subplots(m, 1, squeeze=False, sharex=True)[:, 0]
    height = 2.6 * m
    fig.subplots_adjust(
        left=0.1, right=0.75, top=1 - 0.45 / height, bottom=0.5 / height, hspace=0.3
    )
    colors = robot_colors(n)
    stride = _stride(len(traj.t), n)
    if stride > 1:
        notes.append(f"curves drawn through every {stride}th state")
    k = _states(len(traj.t), stride)
    t = traj.t[k]
    t0, t1 = float(traj.t[0]), float(traj.t[-1])
    outcome = _outcomes(traj)
    warned = _warnings(summary, n_tasks)
    failed = [(i, at) for i, at in enumerate(traj.failed_at()) if at is not None]
    for j, ax in enumerate(axes):
        handles: dict[str, Any] = {}
        ax.add_collection(
            LineCollection(
                list(np.stack([np.broadcast_to(t, (n, len(t))), data[k, j].T], axis=-1)),
                colors=colors,
            )
        )
        _robot_legend(handles, colors, [])
        if values == "alpha":
            ax.plot(t, data[k, j].sum(-1), "k--", lw=0.8)
            handles["sum"] = Line2D([], [], color="k", ls="--", lw=0.8)
        else:
            ax.axhline(0.0, color="k", lw=0.8)
        deadline = scenario.tasks[j].deadline
        missed = outcome[j] == "missed"
        line = MISSED_COLOR if missed else "0.3"
        late = deadline > t1  # no line: the time axis ends at the horizon
        if not late:
            ax.axvline(deadline, color=line, ls=":", lw=1.5 if missed else 1)
            handles[f"deadline t_m = {deadline:g} s"] = Line2D([], [], color=line, ls=":")
        if warned[j] is not None:
            ax.axvline(warned[j], color="tab:orange", ls="--", lw=1)
            handles[f"early warning at {warned[j]:g} s"] = Line2D(
                [], [], color="tab:orange", ls="--"
            )
        for i, at in failed[:MAX_LEGEND_ROBOTS]:
            ax.axvline(at, color=colors[i], ls="-.", lw=1.2)
            handles[f"robot {i} fails"] = Line2D([], [], color=colors[i], ls="-.", lw=1.2)
        title = f"task {j}: {outcome[j] or 'pending'}"
        title += f" (deadline {deadline:g} s, after the horizon)" if late else ""
        ax.set_title(title, fontsize=9, loc="right", color=MISSED_COLOR if missed else "k")
        ax.set_ylabel(f"{ylabel}, task {j}")
        ax.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
        ax.autoscale_view(scalex=False)  # the curves are a collection: scale y to them
        ax.legend(
            list(handles.values()),
            list(handles),
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
        )
    if len(failed) > MAX_LEGEND_ROBOTS:
        notes.append(f"failure lines for {MAX_LEGEND_ROBOTS} of {len(failed)} failed robots")
    axes[-1].set_xlabel("t (s)")
    _report(path, notes)
    fig.savefig(path, dpi=110)


def plot_coefficients(
    scenario: Scenario, traj: Trajectory, path: Path, summary: dict[str, Any] | None = None
) -> None:
    """Splitting coefficients over time (Fig. 3), one panel per task."""
    _per_task(scenario, traj, "alpha", path, r"$\alpha_{m,i}$", summary)


def plot_barriers(
    scenario: Scenario, traj: Trajectory, path: Path, summary: dict[str, Any] | None = None
) -> None:
    """Eq. 6 barrier values h_{m}(x_i, t) over time, one panel per task."""
    _per_task(scenario, traj, "h", path, r"$h_m(x_i,t)$", summary)


def plot_all(
    scenario: Scenario,
    traj: Trajectory,
    out: Path,
    summary: dict[str, Any] | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Path]:
    """Write the three figures into ``out``; return their paths.

    ``summary`` (``summary.json``'s content) adds each task's early-warning time; ``progress``
    is called with 1 after each figure (a progress bar's ``update``).
    """
    paths = [out / "trajectories.png", out / "alpha.png", out / "barrier.png"]
    for fn, p in zip((plot_trajectories, plot_coefficients, plot_barriers), paths, strict=True):
        fn(scenario, traj, p, summary)
        if progress is not None:
            progress(1)
    return paths
