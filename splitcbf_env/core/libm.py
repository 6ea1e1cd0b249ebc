"""tan and atan2 of the C library, for arrays (docs/model.md §10).

The fused engine (numba) calls the C library's functions; numpy's SIMD float64 versions differ
from them in the last bit on some CPUs, and the two engines must agree bit for bit (a last-bit
difference can flip the splitting update's switch, docs/model.md §3). So the numpy engine's
unicycle formulas call these too.
"""

from __future__ import annotations

import math

import numpy as np

from ..types import FloatArray
from .compiled import kernel

__all__ = ["atan2_flat", "tan_flat"]


@kernel()
def tan_flat(z: FloatArray) -> FloatArray:
    """``math.tan`` of every entry of a 1-D array."""
    out = np.empty_like(z)
    for i in range(z.shape[0]):
        out[i] = math.tan(z[i])
    return out


@kernel()
def atan2_flat(y: FloatArray, x: FloatArray) -> FloatArray:
    """``math.atan2`` of every pair of entries of two 1-D arrays of one length."""
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = math.atan2(y[i], x[i])
    return out
