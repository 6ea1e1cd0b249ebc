"""numpy's scalar maximum, minimum and clip of floats, NaN propagating, for the kernels."""

from __future__ import annotations

import numpy as np

from ..core.compiled import kernel

__all__ = ["clip", "maximum", "minimum"]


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
