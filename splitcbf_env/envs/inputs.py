"""Checks of what a caller passes to an env's ``reset`` and ``step``, one function per argument.

:class:`~splitcbf_env.envs.batched.BatchedEnv` and every adapter over it (PettingZoo parallel and
AEC, the SB3 ``VecEnv``, RLlib) use these, so a bad value gets the same one-line
:class:`EnvInputError` naming the argument everywhere, and nothing is silently converted.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..types import BoolArray, FloatArray

__all__ = ["EnvInputError", "as_actions", "check_mask", "check_options", "check_seed"]


class EnvInputError(ValueError, TypeError):
    """A bad argument of an env's ``reset`` or ``step``; the message names it.

    Both a ``ValueError`` and a ``TypeError``, so callers catching either see it.
    """


def check_seed(seed: object) -> int | None:
    """``seed`` as an int >= 0 (Python or numpy integer) or None; bools and floats are refused."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise EnvInputError(f"seed must be an int >= 0 or None, got {seed!r}")
    return int(seed)


def check_options(options: object) -> dict[str, Any] | None:
    """``options`` of ``reset``: a dict (its keys are not used) or None."""
    if options is not None and not isinstance(options, dict):
        raise EnvInputError(f"options must be a dict or None, got {type(options).__name__}")
    return options


def check_mask(mask: object, size: int) -> BoolArray:
    """A bool mask of shape ``(size,)`` (all True if None); ints and floats are refused."""
    if mask is None:
        return np.ones(size, dtype=bool)
    arr = np.asarray(mask)
    if arr.dtype != np.bool_:
        raise EnvInputError(f"mask must be a bool array, got dtype {arr.dtype}")
    if arr.shape != (size,):
        raise EnvInputError(f"mask must have shape ({size},), got {arr.shape}")
    return arr


def as_actions(value: object, shape: tuple[int, ...], name: str) -> FloatArray:
    """``value`` as float64 of ``shape``: real numbers only (no bools, strings, complex)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise EnvInputError(f"{name} is not numeric: {value!r}") from None
    if arr.dtype.kind not in "iuf":
        raise EnvInputError(f"{name} is not numeric (real numbers), got dtype {arr.dtype}")
    if arr.shape != shape:
        raise EnvInputError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr.astype(np.float64)
