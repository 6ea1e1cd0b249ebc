"""User-facing errors that the ``splitcbf`` command reports as one line (exit status 2), and the
argument types of its flags that reject bad values with a message naming the flag."""

from __future__ import annotations

import argparse
import difflib
import math
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "UsageError",
    "checked_float",
    "non_negative_float",
    "non_negative_int",
    "positive_int",
    "scenario_name",
    "seed_below",
]


class UsageError(ValueError):
    """A command-line flag or function argument has a bad value; the message names it."""


def _integer(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        value = low - 1
    if value < low:
        raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    return _integer(text, 1)


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _integer(text, 0)


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def checked_float(check: Callable[[float], float]) -> Callable[[str], float]:
    """argparse type: a number that ``check`` accepts; its error message becomes the flag's."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        try:
            return check(value)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def seed_below(limit: int) -> Callable[[str], int]:
    """argparse type: an integer seed in ``[0, limit)`` (numpy's generators take any
    non-negative integer; ``np.random.seed``, which SB3 calls, needs ``limit`` = 2**32)."""

    def seed(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = -1
        if not 0 <= value < limit:
            raise argparse.ArgumentTypeError(
                f"expected an integer seed in [0, 2**{limit.bit_length() - 1}), got {text!r}"
            )
        return value

    return seed


def _folded(name: str) -> str:
    return name.lower().replace("-", "_")


def scenario_name(text: str) -> str:
    """argparse type: a built-in scenario's name or an existing file; else the closest names."""
    from .config import BUILTIN_SCENARIOS

    if text in BUILTIN_SCENARIOS or Path(text).is_file():
        return text
    folded = {_folded(name): name for name in BUILTIN_SCENARIOS}
    close = [folded[c] for c in difflib.get_close_matches(_folded(text), folded, n=1)]
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise argparse.ArgumentTypeError(
        f"{text!r} is neither a built-in scenario ({', '.join(BUILTIN_SCENARIOS)}) nor a file{hint}"
    )
