"""tan of the C library, for arrays (docs/model.md §10).

The kernels (numba) call the C library's functions; numpy's SIMD float64 versions differ from
them in the last bit on some CPUs, and a last-bit difference can flip the splitting update's
switch (docs/model.md §3). So the input polygon's constants (core/unicycle.py: turn_bound),
computed in numpy, call this too.
"""

from __future__ import annotations

import math

import numpy as np

from ..types import FloatArray
from .compiled import kernel

__all__ = ["tan_flat"]


@kernel()
def tan_flat(z: FloatArray) -> FloatArray:
    """``math.tan`` of every entry of a 1-D array."""
    out = np.empty_like(z)
    for i in range(z.shape[0]):
        out[i] = math.tan(z[i])
    return out
