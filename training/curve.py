"""The learning curve both training engines write: per-copy episode statistics and ``progress.csv``.

:class:`EpisodeTally` follows the running episode of every copy of a batched env (team return:
the sum over steps of the mean robot reward; collisions: robot-steps in contact) and reports each
episode's statistics when its copy ends. :func:`curve_row` turns the latest finished episodes into
one row of ``progress.csv`` (mean over the last :data:`WINDOW` episodes), and :func:`write_curve`
writes the rows.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from splitcbf_env.envs.batched import Transition
from splitcbf_env.outputs import atomic_write_text
from splitcbf_env.types import BoolArray

__all__ = [
    "CURVE_FIELDS",
    "CURVE_KEYS",
    "WINDOW",
    "EpisodeTally",
    "curve_row",
    "read_curve",
    "write_curve",
]

CURVE_KEYS = ("return", "targets", "missed", "collisions")
"""The episode statistics of the learning curve."""

WINDOW = 50
"""Each row of the curve averages the last ``WINDOW`` finished episodes (all while fewer)."""

CURVE_FIELDS = ("timesteps", "wall_s", "episodes", "window", *CURVE_KEYS)
"""The columns of ``progress.csv``."""


class EpisodeTally:
    """Running team return and collisions per copy; an episode's statistics when it ends."""

    def __init__(self, copies: int) -> None:
        """Start every copy's tally at zero."""
        self._ret = np.zeros(copies)
        self._coll = np.zeros(copies)

    def add(
        self, tr: Transition, live: BoolArray | None = None
    ) -> list[tuple[int, dict[str, float]]]:
        """Count a step of the copies in ``live`` (all by default); (copy, stats) of each end."""
        live = np.ones(tr.done.shape, dtype=bool) if live is None else live
        self._ret += np.where(live, tr.reward.mean(axis=-1), 0.0)
        self._coll += np.where(live, np.sum(tr.info["collision"], axis=-1), 0.0)
        ended = []
        for e in np.flatnonzero(tr.done & live):
            stats = {
                "return": float(self._ret[e]),
                "targets": float(np.sum(tr.state.detected[e])),
                "missed": float(np.sum(tr.state.missed[e])),
                "collisions": float(self._coll[e]),
                "length": float(tr.state.k[e]),
            }
            ended.append((int(e), stats))
            self._ret[e] = self._coll[e] = 0.0
        return ended


def curve_row(
    timesteps: int, wall_s: float, episodes: int, recent: Sequence[dict[str, float]]
) -> dict[str, float]:
    """One row: timesteps, wall time, episodes so far, the window's size and its means."""
    window = recent[-WINDOW:]
    row = {
        "timesteps": float(timesteps),
        "wall_s": wall_s,
        "episodes": float(episodes),
        "window": float(len(window)),
    }
    for key in CURVE_KEYS:
        row[key] = float(np.mean([ep[key] for ep in window]))
    return row


def write_curve(path: Path, rows: Sequence[dict[str, float]]) -> None:
    """Write the rows as CSV (a header line, then one line per row; the header even with none).

    The file is replaced atomically, so a kill leaves the previous version, never a cut row.
    """
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=CURVE_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, text.getvalue())


def read_curve(path: Path, until: int) -> list[dict[str, float]]:
    """The rows of an existing curve up to ``until`` timesteps (a resumed run keeps them)."""
    if not path.is_file():
        return []
    with path.open() as f:
        rows = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    return [row for row in rows if row["timesteps"] <= until]
