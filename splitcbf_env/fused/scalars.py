"""numpy's scalar maximum, minimum and clip of floats, NaN propagating, and the class-K function,
for the kernels."""

from __future__ import annotations

import numpy as np

from ..core.classk import kappa as class_k
from ..core.compiled import kernel

__all__ = ["clip", "kappa", "maximum", "minimum"]

kappa = kernel(error_model="numpy")(class_k)  # the class-K function (core/classk.py)


@kernel(error_model="numpy")
def maximum(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates)."""
    return a if a >= b or np.isnan(a) else b


@kernel(error_model="numpy")
def minimum(a: float, b: float) -> float:
    """``np.minimum`` of two floats (NaN propagates)."""
    return a if a <= b or np.isnan(a) else b


@kernel(error_model="numpy")
def clip(a: float, lo: float, hi: float) -> float:
    """``np.clip`` of a float."""
    return minimum(maximum(a, lo), hi)
