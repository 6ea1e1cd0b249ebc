"""The per-robot filter QP (paper eq. 19, docs/model.md §5) as data, and its result.

Every robot solves

    min_u |u - u_ref|^2   s.t.   G_r u <= b_r  (rows r),   |u| <= v_max,

the Euclidean projection of ``u_ref`` onto half-planes intersected with the speed disc. Since
P = 2 p1 I, eq. 19 with q = -2 p1 u_ref is exactly this problem. Problems are flattened to ``P``
robots (all robots of all environments) with ``R`` rows each; unused rows have ``valid = False``.

Row kinds and their relaxation priority (docs/model.md §6, highest first; the speed disc is never relaxed):
``input`` (level -1: a unicycle's input polygon, docs/dynamics.md; like the disc never relaxed,
since both solvers relax levels 0, 1, ... and keep every lower level as it is), ``obstacle``,
``wall`` and ``robot`` (level 0), ``connectivity`` (level 1), ``deadline`` (level 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from ..types import BoolArray, FloatArray, IntArray

__all__ = [
    "FilterProblem",
    "FilterResult",
    "FilterStatus",
    "RowKind",
]


class RowKind(IntEnum):
    """Barrier kinds of the filter rows; :attr:`level` is the relaxation priority (§6).

    The speed disc is not a row: it is never relaxed. Lower levels are kept first; deadline rows
    add their rank by share to their base level (see :class:`FilterProblem`).
    """

    OBSTACLE = 0
    ROBOT = 1
    CONNECTIVITY = 2
    DEADLINE = 3
    INPUT = 4  # a unicycle's input bounds (docs/dynamics.md): level -1, never relaxed
    WALL = 5  # a wall segment (docs/model.md §9.6): level 0, as obstacles

    @property
    def level(self) -> int:
        """Base relaxation level: input rows -1 (never relaxed), obstacle, wall and robot rows 0,
        connectivity 1, deadline rows 2."""
        return _LEVELS[self]

    @property
    def label(self) -> str:
        """Lower-case name, as in ``"deadline[0]"``."""
        return self.name.lower()


_LEVELS = {
    RowKind.OBSTACLE: 0,
    RowKind.ROBOT: 0,
    RowKind.CONNECTIVITY: 1,
    RowKind.DEADLINE: 2,
    RowKind.INPUT: -1,
    RowKind.WALL: 0,
}


class FilterStatus(IntEnum):
    """Per-robot filter status codes (§6)."""

    OK = 0  # every row holds
    RELAXED = 1  # the set was empty: lowest-priority rows relaxed by the least amount
    FALLBACK = 2  # the selected backend failed; the exact solver's answer was used
    INVALID_INPUT = 3  # non-finite problem data; u is NaN and must not be applied
    OFF = 4  # the filter is switched off (ablations): nothing was solved

    @property
    def label(self) -> str:
        """Lower-case name (``"ok"``, ``"relaxed"``, ...)."""
        return self.name.lower()


@dataclass(frozen=True, slots=True)
class FilterProblem:
    """A batch of 2-D projection problems.

    Attributes:
        u_ref: the point to project ``(P, 2)``; v_max: disc radii ``(P,)``.
        G: row normals ``(P, R, 2)``; b: right-hand sides ``(P, R)``; valid: used rows ``(P, R)``.
        kind: row kind codes ``(P, R)``; index: obstacle, robot or task index of the row ``(P, R)``.
        weight: how far a row yields per unit of its level's slack when the set is empty
            ``(P, R)``: 1 for unit rows; 1 / alpha for deadline rows, so a robot relaxes the tasks
            it holds a small share of first (slack in the units of the split barrier alpha h).
        level: relaxation priority ``(P, R)``, lower first kept: input rows -1 (never relaxed),
            obstacle and robot rows 0,
            connectivity 1, deadline rows 2 + their rank by share (largest alpha first, ties by
            earlier deadline), so a robot that cannot serve all its tasks commits to one.
    """

    u_ref: FloatArray
    v_max: FloatArray
    G: FloatArray
    b: FloatArray
    valid: BoolArray
    kind: IntArray
    index: IntArray
    weight: FloatArray
    level: IntArray

    @property
    def size(self) -> int:
        """Number of problems P."""
        return int(self.u_ref.shape[0])

    @classmethod
    def without_rows(cls, u_ref: FloatArray, v_max: FloatArray) -> FilterProblem:
        """Problems ``(P,)`` with no row slots (R = 0)."""
        p = u_ref.shape[0]
        empty = np.zeros((p, 0))
        ints = empty.astype(np.int64)
        return cls(
            u_ref, v_max, np.zeros((p, 0, 2)), empty, empty.astype(bool), ints, ints, empty, ints
        )


@dataclass(frozen=True, slots=True)
class FilterResult:
    """Solution of a :class:`FilterProblem` batch.

    Attributes:
        u: filtered velocities ``(P, 2)`` (NaN where the status is ``invalid_input``).
        status: :class:`FilterStatus` codes ``(P,)``.
        slack: violation ``max(0, G_r u - b_r) / |G_r|`` of each row in speed units ``(P, R)``.
        relaxed: rows the solver had to relax ``(P, R)``.
        problem: the problem that was solved, to name relaxed rows.
        largest, kinds, tasks: a result that kept no rows (R = 0) carries instead each problem's
            largest slack ``(P,)``, relaxed kinds ``(P, len(RowKind))`` and relaxed tasks
            ``(P, M)``, which :meth:`max_slack`, :meth:`relaxed_kinds` and
            :meth:`relaxed_tasks` return (``None`` when the rows are kept).
    """

    u: FloatArray
    status: IntArray
    slack: FloatArray
    relaxed: BoolArray
    problem: FilterProblem
    largest: FloatArray | None = None
    kinds: BoolArray | None = None
    tasks: BoolArray | None = None

    @classmethod
    def switched_off(cls, u: FloatArray, v_max: FloatArray) -> FilterResult:
        """The result when the filter is off: ``u`` applied, status ``off``, no rows, no slack."""
        problem = FilterProblem.without_rows(u, v_max)
        return cls(u, np.full(u.shape[0], FilterStatus.OFF), problem.b, problem.valid, problem)

    def relaxed_rows(self, p: int) -> list[str]:
        """Names like ``"deadline[0]"`` of the rows relaxed in problem ``p``."""
        if self.kinds is not None:
            raise ValueError("this filter result kept no rows: ask for the full result")
        rows = np.flatnonzero(self.relaxed[p])
        kind, index = self.problem.kind[p], self.problem.index[p]
        return [f"{RowKind(kind[r]).label}[{index[r]}]" for r in rows]

    def relaxed_kinds(self) -> BoolArray:
        """Which row kinds were relaxed, per problem ``(P, len(RowKind))``."""
        if self.kinds is not None:
            return self.kinds
        p, r = np.nonzero(self.relaxed)
        out = np.zeros((self.relaxed.shape[0], len(RowKind)), dtype=bool)
        out[p, self.problem.kind[p, r]] = True
        return out

    def relaxed_tasks(self, n_tasks: int) -> BoolArray:
        """Which tasks' deadline rows were relaxed, per problem ``(P, n_tasks)``."""
        if self.tasks is not None:
            return self.tasks
        p, r = np.nonzero(self.relaxed & (self.problem.kind == RowKind.DEADLINE))
        out = np.zeros((self.relaxed.shape[0], n_tasks), dtype=bool)
        out[p, self.problem.index[p, r]] = True
        return out

    def max_slack(self) -> FloatArray:
        """Largest slack per problem ``(P,)``."""
        if self.largest is not None:
            return self.largest
        return np.max(self.slack, axis=-1, initial=0.0)


_KEEP_ROWS = 16  # below this many row slots, compaction costs more than it saves


def compact_rows(
    G: FloatArray, valid: BoolArray, *columns: FloatArray, force: bool = False
) -> tuple[FloatArray, BoolArray, list[FloatArray]]:
    """Move valid rows first and drop row slots no problem uses (keeps ``R`` small).

    Problems with at most 16 row slots, or whose slots are all used by some problem, are
    returned as they are, unless ``force``.

    ``G`` is ``(P, R, 2)``; ``valid`` and every extra column are ``(P, R)``.
    """
    width = int(np.max(np.sum(valid, axis=-1), initial=0))
    if not force and (G.shape[1] <= _KEEP_ROWS or width == G.shape[1]):
        return G, valid, list(columns)  # small enough: unused slots cost the solver nothing
    order = np.argsort(~valid, axis=-1, kind="stable")[:, :width]
    take = [np.take_along_axis(c, order, axis=1) for c in columns]
    return (
        np.take_along_axis(G, order[..., None], axis=1),
        np.take_along_axis(valid, order, axis=1),
        take,
    )
