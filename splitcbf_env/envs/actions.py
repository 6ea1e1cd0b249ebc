"""Action decoding shared by the PettingZoo env and the vectorized env."""

from __future__ import annotations

import numpy as np

from ..types import BoolArray, FloatArray

__all__ = ["ACTION_MODES", "clip_actions"]

ACTION_MODES = ("coverage", "velocity")


def clip_actions(action: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Clip finite actions ``(B, N, 2)`` to [-1, 1]; return them and which were clipped."""
    return np.clip(action, -1.0, 1.0), np.any(np.abs(action) > 1.0, axis=-1)
