"""The fused step: every copy's whole step in one compiled call (parallel over large batches).

Per copy e, in Algorithm 1's order: reference and filter (:func:`.filter.filter_copy`), motion,
events and coefficients (:func:`.advance.advance_copy`), then observations, rewards and the
coverage gradient at the new state (:mod:`.observe`). The numpy path (:mod:`splitcbf_env.engine`
and the env's rewards and observations) is the reference implementation; the two agree to 1e-9
over whole episodes (tests/test_fused.py).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..core.observations import ObservationConfig
from ..core.rewards import RewardConfig
from ..core.world import World, WorldState
from ..engine import check_input
from ..types import FloatArray
from .advance import advance_copy
from .filter import filter_copy
from .layout import Consts, State, Step, allocate, pack, to_state, to_world_state
from .observe import coverage_copy, observe_copy, reward_copy

__all__ = ["PARALLEL_MIN_COPIES", "FusedStep"]

PARALLEL_MIN_COPIES = 16
"""From this many copies on, the copies are stepped on numba's thread pool."""


@njit(cache=True, nogil=True)
def _step_copy(c: Consts, s: State, e: int, out: Step, new: State) -> None:
    filter_copy(c, s, e, out)
    advance_copy(c, s, e, out, new)
    observe_copy(c, new, e, out)
    reward_copy(c, new, e, out)
    coverage_copy(c, new, e, out)


@njit(cache=True, nogil=True)
def _serial(c: Consts, s: State, out: Step, new: State) -> None:
    for e in range(s.k.shape[0]):
        _step_copy(c, s, e, out, new)


@njit(cache=True, nogil=True, parallel=True)
def _parallel(c: Consts, s: State, out: Step, new: State) -> None:
    for e in prange(s.k.shape[0]):
        _step_copy(c, s, e, out, new)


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
        run = _parallel if batch >= PARALLEL_MIN_COPIES else _serial
        run(self.consts, to_state(state), out, new)
        u_ref = np.where(state.failed[..., None], 0.0, out.u_ref)
        check_input(out.status, u_ref, state)
        return to_world_state(new), out
