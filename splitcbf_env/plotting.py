"""Paper-style figures (Fig. 1-3): trajectories with task and safe-set circles, alpha and h.

A robot failure (docs/model.md §9.1) is marked by a cross at the failure position in the
trajectory plot and by a vertical line in the robot's colour in the per-task plots.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.patches import Circle

from .config import Scenario
from .render import OBSTACLE_STYLE, robot_colors, task_colors
from .simulate import Trajectory

__all__ = ["plot_all", "plot_barriers", "plot_coefficients", "plot_trajectories"]


HEADING_EVERY = 2.0  # s between heading arrows on a unicycle's path


def _obstacles(ax: Axes, scenario: Scenario, traj: Trajectory) -> None:
    """Still obstacles as grey discs; a moving one at its start (pale) and end, with its path."""
    for k, obs in enumerate(scenario.obstacles):
        start, end = traj.obstacles[0, k], traj.obstacles[-1, k]
        ax.add_patch(Circle(end, obs.radius, **OBSTACLE_STYLE))
        if obs.speed == 0.0:
            continue
        ax.add_patch(Circle(start, obs.radius, **OBSTACLE_STYLE, alpha=0.3))
        ax.annotate(
            "", end, start, arrowprops={"arrowstyle": "->", "color": "0.35", "ls": "--"}, zorder=1
        )
        ax.annotate(f"obstacle {k}, t=0", start, ha="center", va="center", fontsize=7)


def _headings(
    ax: Axes, scenario: Scenario, traj: Trajectory, i: int, color: tuple[float, ...]
) -> None:
    """Arrows along a unicycle's heading at the start, every few seconds and at the end."""
    every = max(1, round(HEADING_EVERY / scenario.dt))
    k = np.unique(np.r_[np.arange(0, len(traj.t), every), len(traj.t) - 1])
    length = scenario.robots[i].radius
    theta = traj.heading[k, i]
    ax.quiver(
        traj.x[k, i, 0],
        traj.x[k, i, 1],
        length * np.cos(theta),
        length * np.sin(theta),
        color=color,
        angles="xy",
        scale_units="xy",
        scale=1.0,
        width=0.004,
        zorder=3,
    )


def plot_trajectories(scenario: Scenario, traj: Trajectory, path: Path) -> None:
    """Robot paths, task discs, the safe-set circle at t = 0 and half-way, obstacles, targets.

    Moving obstacles are drawn at their start (pale) and end with their path; a unicycle's
    heading is drawn as arrows every ``HEADING_EVERY`` seconds.
    """
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    v = max(r.v_max for r in scenario.robots)
    for m, (task, color) in enumerate(
        zip(scenario.tasks, task_colors(len(scenario.tasks)), strict=True)
    ):
        ax.add_patch(Circle(task.center, task.radius, color=color, alpha=0.25))
        for frac, style in ((0.0, "--"), (0.5, ":")):
            radius = task.radius + v * task.deadline * (1.0 - frac)
            ax.add_patch(Circle(task.center, radius, fill=False, ls=style, color=color))
        ax.annotate(
            f"task {m}\n$t_m$={task.deadline:g} s",
            task.center,
            ha="center",
            va="center",
            fontsize=8,
        )
    _obstacles(ax, scenario, traj)
    for target in scenario.targets:
        ax.plot(*target.position, "kx", ms=6)
    colors = robot_colors(len(scenario.robots))
    for i, robot in enumerate(scenario.robots):
        ax.plot(traj.x[:, i, 0], traj.x[:, i, 1], lw=1.5, color=colors[i], label=f"robot {i}")
        ax.add_patch(Circle(traj.x[0, i], robot.radius, fill=False, color=colors[i]))
        ax.add_patch(Circle(traj.x[-1, i], robot.radius, color=colors[i], alpha=0.6))
        if robot.is_unicycle:
            _headings(ax, scenario, traj, i, colors[i])
        at = traj.failed_at()[i]
        if at is not None:
            where = traj.x[int(np.searchsorted(traj.t, at)), i]
            ax.plot(*where, "x", color="k", ms=12, mew=2.5)
            ax.annotate(
                f"robot {i} failed at {at:g} s",
                where,
                xytext=(8, 8),
                textcoords="offset points",
                fontsize=8,
            )
    conn = scenario.connectivity
    if conn is not None:
        ax.add_patch(Circle(conn.center, conn.radius, fill=False, color="tab:blue", lw=0.8))
    ax.set_aspect("equal")
    ax.autoscale_view()
    pts = np.concatenate([traj.x.reshape(-1, 2), traj.obstacles.reshape(-1, 2)])
    lo = pts.min(0) - 80
    hi = pts.max(0) + 80
    ax.set_xlim(min(lo[0], 0), max(hi[0], 500))
    ax.set_ylim(min(lo[1], 0), max(hi[1], 500))
    ax.set_title(f"{scenario.name}: trajectories (dashed: safe set at t=0, dotted: t=t_m/2)")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _per_task(scenario: Scenario, traj: Trajectory, values: str, path: Path, ylabel: str) -> None:
    data = getattr(traj, values)
    m = data.shape[1]
    fig, axes = plt.subplots(m, 1, figsize=(6.4, 2.6 * m), squeeze=False, sharex=True)
    colors = robot_colors(data.shape[2])
    for j, ax in enumerate(axes[:, 0]):
        for i in range(data.shape[2]):
            ax.plot(traj.t, data[:, j, i], color=colors[i], label=f"robot {i}")
        if values == "alpha":
            ax.plot(traj.t, data[:, j].sum(-1), "k--", lw=0.8, label="sum")
        else:
            ax.axhline(0.0, color="k", lw=0.8)
        ax.axvline(scenario.tasks[j].deadline, color="tab:red", ls=":", lw=1)
        for i, at in enumerate(traj.failed_at()):
            if at is not None:
                ax.axvline(at, color=f"C{i % 10}", ls="-.", lw=1.2, label=f"robot {i} fails")
        ax.set_ylabel(f"{ylabel}, task {j}")
        ax.legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_coefficients(scenario: Scenario, traj: Trajectory, path: Path) -> None:
    """Splitting coefficients over time (Fig. 3), one panel per task."""
    _per_task(scenario, traj, "alpha", path, r"$\alpha_{m,i}$")


def plot_barriers(scenario: Scenario, traj: Trajectory, path: Path) -> None:
    """Eq. 6 barrier values h_{m}(x_i, t) over time, one panel per task."""
    _per_task(scenario, traj, "h", path, r"$h_m(x_i,t)$")


def plot_all(scenario: Scenario, traj: Trajectory, out: Path) -> list[Path]:
    """Write the three figures into ``out``; return their paths."""
    paths = [out / "trajectories.png", out / "alpha.png", out / "barrier.png"]
    for fn, p in zip((plot_trajectories, plot_coefficients, plot_barriers), paths, strict=True):
        fn(scenario, traj, p)
    return paths
