"""The fused step: every copy's whole step in one compiled call (threads over large batches).

Per copy e, in Algorithm 1's order: reference and filter (:func:`.filter.filter_copy`), motion,
events and coefficients (:func:`.advance.advance_copy`), then observations, rewards and the
coverage gradient at the new state (:mod:`.observe`). The numpy path (:mod:`splitcbf_env.engine`
and the env's rewards and observations) is the reference implementation; the two agree to 1e-9
over whole episodes (tests/test_fused.py).
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from ..core.compiled import kernel, notify_first_compile
from ..core.observations import ObservationConfig
from ..core.rewards import RewardConfig
from ..core.world import World, WorldState
from ..engine import check_input
from ..types import FloatArray
from .advance import advance_copy
from .filter import filter_copy
from .layout import Consts, State, Step, allocate, pack, to_state, to_world_state
from .memory import mark_copy, mark_start, memory_observe_copy, observe_all
from .observe import coverage_copy, observe_copy, reward_copy

__all__ = ["PARALLEL_MIN_COPIES", "FusedStep"]

PARALLEL_MIN_COPIES = 64
"""Each thread steps at least this many copies: batches from twice this size run in threads."""

THREADS = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
"""Threads for large batches: numba's thread count (the CPUs, or ``NUMBA_NUM_THREADS``)."""

COMPILING = "the fused env step with numba: about 25 s on an idle machine, minutes on a busy one"
"""What the first step compiles, for the notice on stderr before a cold compile."""

_POOL: tuple[int, ThreadPoolExecutor] | None = None


def _pool() -> ThreadPoolExecutor:
    """The process's worker threads (a forked child builds its own: it inherits no threads)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(THREADS - 1, thread_name_prefix="splitcbf"))
    return _POOL[1]


@kernel(error_model="numpy")
def _run(c: Consts, s: State, out: Step, new: State, start: int, stop: int) -> None:
    """Step copies ``start .. stop - 1`` (the GIL is released: threads run chunks at once)."""
    for e in range(start, stop):
        filter_copy(c, s, e, out)
        advance_copy(c, s, e, out, new)
        mark_copy(c, s, e, new)
        observe_copy(c, new, e, out)
        memory_observe_copy(c, new, e, out)
        reward_copy(c, new, e, out)
        coverage_copy(c, new, e, out)


class FusedStep:
    """The compiled step of one world with the env's options.

    Args:
        world: the static world.
        velocity_mode: actions are nominal velocities (else eq. 13's coverage term).
        observation, reward: the env's observation slots and reward weights.
    """

    def __init__(
        self,
        world: World,
        *,
        velocity_mode: bool,
        observation: ObservationConfig,
        reward: RewardConfig,
    ) -> None:
        """Pack the world's constants once."""
        self.consts = pack(
            world, velocity_mode=velocity_mode, observation=observation, reward=reward
        )

    def __call__(self, state: WorldState, action: FloatArray) -> tuple[WorldState, Step]:
        """Step every copy of ``state`` with clipped actions ``(B, N, 2)``: new state, outputs."""
        batch = state.x.shape[0]
        new, out = allocate(self.consts, batch)
        out.action[...] = action
        args = (self.consts, to_state(state), out, new)
        notify_first_compile(_run, COMPILING)
        chunks = min(THREADS, batch // PARALLEL_MIN_COPIES)
        if chunks < 2:
            _run(*args, 0, batch)
        else:
            bounds = [batch * i // chunks for i in range(chunks + 1)]
            pool = _pool()
            jobs = [pool.submit(_run, *args, lo, hi) for lo, hi in itertools.pairwise(bounds[1:])]
            _run(*args, 0, bounds[1])  # the first chunk in this thread
            for job in jobs:
                job.result()
        check_input(out.status, out.u_ref, state)  # a failed robot is never invalid input
        return to_world_state(new), out

    @property
    def cells(self) -> int:
        """G, the coverage grid's cells (:mod:`.memory`)."""
        return int(self.consts.cell_center.shape[0])

    def start(self, state: WorldState) -> WorldState:
        """Mark the coverage grids of a fresh state (its own arrays, written in place)."""
        mark_start(self.consts, to_state(state))
        return state

    def observe(self, state: WorldState, u: FloatArray) -> tuple[np.ndarray, FloatArray]:
        """Observations ``(B, N, D)`` and coverage gradients ``(B, N, 2)`` at ``state`` with last
        velocities ``u`` (a reset's)."""
        _, out = allocate(self.consts, state.x.shape[0])
        out.u[...] = u
        observe_all(self.consts, to_state(state), out)
        return out.obs, out.coverage_grad
