"""Action decoding shared by the PettingZoo env and the vectorized env."""

from __future__ import annotations

import numpy as np

from ..core.nominal import deadline_pull
from ..core.world import World, WorldState
from ..types import BoolArray, FloatArray

__all__ = ["ACTION_MODES", "clip_actions", "reference"]

ACTION_MODES = ("coverage", "velocity")


def clip_actions(action: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Clip finite actions ``(B, N, 2)`` to [-1, 1]; return them and which were clipped."""
    return np.clip(action, -1.0, 1.0), np.any(np.abs(action) > 1.0, axis=-1)


def reference(world: World, state: WorldState, action: FloatArray, mode: str) -> FloatArray:
    """Reference velocities ``(B, N, 2)`` for clipped actions ``(B, N, 2)``.

    ``velocity``: v_max * action. ``coverage``: v_max * action is the coverage term of eq. 13 and
    the deadline term is added.
    """
    scaled = action * world.v_max[None, :, None]
    if mode == "velocity":
        return scaled
    return scaled + deadline_pull(world, state)
