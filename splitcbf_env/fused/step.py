"""The fused step: every copy's whole step in compiled calls (threads over large batches).

Per copy e, in Algorithm 1's order: reference and filter (:func:`.filter.filter_copy`), motion,
events and coefficients (:func:`.advance.advance_copy`), then observations, rewards and the
coverage gradient at the new state (:mod:`.observe`). With the exact or the ``off`` backend that
is one compiled call; with ``qpsolvers`` the rows of every copy are solved outside between the
two phases of the same kernel. The recorded episodes of tests/test_pinned.py guard its numbers.

The per-copy phases (and the per-copy helpers they call: ``context``, ``_events``, ``_share``)
are inlined into their callers (``inline="always"``): numba increments and decrements the
reference count of every array of every named-tuple argument at each call, about 100 atomic
operations for ``(Consts, State, Step, State)``, which cost more than most phases' own work
(docs/results.md "Where a step's time goes").
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Hashable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numba
import numpy as np

from ..core.compiled import Entry, array_types, kernel
from ..core.observations import ObservationConfig
from ..core.rewards import RewardConfig
from ..core.world import World, WorldState
from ..safety.backend import FilterBackend
from ..safety.problem import FilterProblem, FilterResult, RowKind
from ..types import FloatArray
from .advance import advance_copy, contact_reach
from .filter import NO_SOLVE, OFF, ROWS, SOLVE, Rows, as_problem, filter_copy, row_buffers
from .grid import neighbourhood
from .layout import Consts, State, Step, allocate, check_input, pack, to_state, to_world_state
from .memory import (
    mark_copy,
    mark_start,
    memory_observe_copy,
    reward_coverage_copy,
)
from .observe import coverage_copy, observe_copy, reward_copy

__all__ = ["PARALLEL_MIN_COPIES", "FusedStep"]

PARALLEL_MIN_COPIES = 64
"""Each thread steps at least this many copies: batches from twice this size run in threads."""

THREADS = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
"""Threads for large batches: numba's thread count (the CPUs, or ``NUMBA_NUM_THREADS``)."""

COMPILING = (
    "the fused env step with numba: 2-3 minutes on an idle 2-core machine, more on a busy one"
)
"""What the first step compiles, for the notice on stderr before a cold compile."""

_POOL: tuple[int, ThreadPoolExecutor] | None = None


def _pool() -> ThreadPoolExecutor:
    """The process's worker threads (a forked child builds its own: it inherits no threads)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(THREADS - 1, thread_name_prefix="splitcbf"))
    return _POOL[1]


FILTER, STEP, OBSERVE = 0, 1, 2
"""``_run``'s phases: the reference and filter only; the whole step; a reset's observations."""


@kernel(error_model="numpy")
def _run(
    c: Consts,
    s: State,
    out: Step,
    new: State,
    rows: Rows,
    start: int,
    stop: int,
    reference: bool,
    solver: int,
    phase: int,
) -> None:
    """Copies ``start .. stop - 1`` (the GIL is released: threads run chunks at once).

    The step's phases, shared by every backend: the reference and the filter
    (:func:`.filter.filter_copy` with ``reference`` and ``solver``), then for ``STEP`` the
    motion, events and coefficients (:func:`.advance.advance_copy`) and the observations,
    rewards and coverage gradient at the new state (:mod:`.observe`). ``OBSERVE``: only the
    observations and coverage gradient at ``s`` (a reset's; ``out.u`` the last velocities),
    through the same calls, so they are compiled once.
    """
    for e in range(start, stop):
        if phase == OBSERVE:
            near, at = neighbourhood(s.x[e], contact_reach(c)), s
        else:
            filter_copy(c, s, e, out, rows, reference, solver)
            if phase == FILTER:
                continue
            near = advance_copy(c, s, e, out, new)  # the new centres' cells, built once
            mark_copy(c, s, e, new)
            at = new
        observe_copy(c, at, e, out, near)
        memory_observe_copy(c, at, e, out)
        if phase == STEP:
            reward_copy(c, new, e, out)
            reward_coverage_copy(c, s, e, new, out)
        coverage_copy(c, at, e, out)


def _step_key(args: tuple[Any, ...]) -> Hashable:
    """The :class:`Entry` key of ``_run``'s arguments: within one step object only the state's
    arrays (``args[1]``, from the caller's :class:`WorldState`; ``to_state`` makes them
    C-ordered) and the phase flags can differ in type between calls."""
    return (*(type(p) for p in args[-3:]), *array_types(args[1]))


class FusedStep:
    """The compiled step of one world with the env's options, for any filter backend.

    ``exact``: one compiled call per step. ``qpsolvers``: the compiled rows of every copy, solved
    by :func:`~splitcbf_env.safety.qp_backend.solve_qpsolvers`, then the same compiled motion,
    events, coefficients, observations and rewards. ``off``: the reference clipped to each
    robot's speed disc, status ``off``, no rows.

    Args:
        world: the static world.
        backend: a :class:`~splitcbf_env.safety.backend.FilterBackend` or its name.
        velocity_mode: actions are nominal velocities (else eq. 13's coverage term).
        observation, reward: the env's observation slots and reward weights.
    """

    def __init__(
        self,
        world: World,
        *,
        backend: FilterBackend | str = "exact",
        velocity_mode: bool,
        observation: ObservationConfig,
        reward: RewardConfig,
    ) -> None:
        """Pack the world's constants once."""
        self.world = world
        self.backend = FilterBackend.coerce(backend)
        self.consts = pack(
            world, velocity_mode=velocity_mode, observation=observation, reward=reward
        )
        self._no_rows = row_buffers(self.consts, 0)
        self._solver = {"exact": SOLVE, "qpsolvers": ROWS, "off": OFF}[self.backend.name]
        self._run = Entry(_run, COMPILING, _step_key)

    def _launch(self, args: tuple[Any, ...], batch: int, *phases: Any) -> None:
        """``_run`` over every copy, in threads for large batches (``phases``: its last args)."""
        run = self._run.point((*args, 0, batch, *phases))
        chunks = min(THREADS, batch // PARALLEL_MIN_COPIES)
        if chunks < 2:
            run(*args, 0, batch, *phases)
            return
        bounds = [batch * i // chunks for i in range(chunks + 1)]
        pool = _pool()
        jobs = [
            pool.submit(run, *args, lo, hi, *phases) for lo, hi in itertools.pairwise(bounds[1:])
        ]
        run(*args, 0, bounds[1], *phases)  # the first chunk in this thread
        for job in jobs:
            job.result()

    def solve_rows(self, state: WorldState, out: Step, rows: Rows) -> FilterResult:
        """The kept rows as a :class:`FilterProblem`, solved by the backend; fills ``out``."""
        result = self.backend.solve(as_problem(rows, self.world.disc))
        batch, n = state.failed.shape
        u = result.u.reshape(batch, n, 2)
        out.u_filter[...] = np.where(state.failed[..., None], 0.0, u)
        out.status[...] = result.status.reshape(batch, n)
        out.slack[...] = result.max_slack().reshape(batch, n)
        out.relaxed[...] = result.relaxed_kinds().reshape(out.relaxed.shape)
        tasks = result.relaxed_tasks(self.world.n_tasks)
        out.deadline_relaxed[...] = tasks.reshape(out.deadline_relaxed.shape)
        return result

    def __call__(self, state: WorldState, action: FloatArray) -> tuple[WorldState, Step]:
        """Step every copy of ``state`` with clipped actions ``(B, N, 2)``: new state, outputs."""
        batch = state.x.shape[0]
        new, out = allocate(self.consts, batch)
        out.action[...] = action
        args = (self.consts, to_state(state), out, new)
        if self._solver == ROWS:
            rows = row_buffers(self.consts, batch)
            self._launch((*args, rows), batch, True, ROWS, FILTER)
            self.solve_rows(state, out, rows)
            self._launch((*args, self._no_rows), batch, False, NO_SOLVE, STEP)
        else:
            self._launch((*args, self._no_rows), batch, True, self._solver, STEP)
        check_input(out.status, out.u_ref, state)  # a failed robot is never invalid input
        return to_world_state(new), out

    def start(self, state: WorldState) -> WorldState:
        """Mark the coverage grids of a fresh state (its own arrays, written in place)."""
        mark_start(self.consts, to_state(state))
        return state

    def observe(self, state: WorldState, u: FloatArray) -> Step:
        """Observations and coverage gradients at ``state`` (a reset's, nothing moves) with ``u``
        ``(B, N, 2)`` as the last velocities: the outputs' ``obs``, ``coverage_grad`` and ``u``."""
        batch = state.x.shape[0]
        new, out = allocate(self.consts, batch)
        out.u[...] = u
        args = (self.consts, to_state(state), out, new, self._no_rows)
        self._launch(args, batch, False, NO_SOLVE, OBSERVE)
        return out

    def filter(self, state: WorldState, u_ref: FloatArray, full: bool = False) -> FilterResult:
        """The filter alone at ``state`` for reference velocities ``u_ref`` ``(B, N, 2)``.

        Rows and solve (eq. 17, 19; docs/model.md §4-6) as in a step, nothing moves. A failed
        robot's reference counts as zero and its velocity is exactly zero. ``full``: the
        result's ``problem`` holds every robot's rows (so ``relaxed_rows`` names them) and
        ``slack`` / ``relaxed`` are per row; otherwise the result carries per-robot summaries
        only (``max_slack``, ``relaxed_kinds``, ``relaxed_tasks``). The ``qpsolvers`` backend
        always returns its full result; ``off`` has no rows. Does not raise on non-finite
        input: such robots have status ``invalid_input`` and NaN velocity.
        """
        batch = state.x.shape[0]
        new, out = allocate(self.consts, batch)
        out.u_ref[...] = u_ref
        keep = full or self._solver == ROWS
        rows = row_buffers(self.consts, batch) if keep else self._no_rows
        self._launch(
            (self.consts, to_state(state), out, new, rows), batch, False, self._solver, FILTER
        )
        if self._solver == ROWS:
            return self.solve_rows(state, out, rows)
        u, status = out.u_filter.reshape(-1, 2), out.status.reshape(-1)
        disc = np.broadcast_to(self.world.disc, state.failed.shape).reshape(-1)
        if self._solver == OFF:
            return replace(FilterResult.switched_off(u, disc), status=status)
        if full:
            problem = as_problem(rows, self.world.disc)
            width = problem.b.shape[1]
            slack = rows.slack[:, :, :width].reshape(-1, width)
            relaxed = rows.relaxed[:, :, :width].reshape(-1, width)
            return FilterResult(u=u, status=status, slack=slack, relaxed=relaxed, problem=problem)
        none = FilterProblem.without_rows(
            np.where(state.failed[..., None], 0.0, u_ref).reshape(-1, 2), disc
        )
        return FilterResult(
            u,
            status,
            none.b,
            none.valid,
            none,
            largest=out.slack.reshape(-1),
            kinds=out.relaxed.reshape(-1, len(RowKind)),
            tasks=out.deadline_relaxed.reshape(-1, self.world.n_tasks),
        )
