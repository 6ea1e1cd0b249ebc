"""User-facing errors that the ``splitcbf`` command reports as one line (exit status 2), and the
argument types of its flags that reject bad values with a message naming the flag."""

from __future__ import annotations

import argparse
import math

__all__ = ["UsageError", "non_negative_float", "non_negative_int", "positive_int"]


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
