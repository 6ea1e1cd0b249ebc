"""numpy's float64 summation order, for the compiled kernels (docs/model.md §10).

``np.sum`` over a contiguous run adds fewer than 8 numbers in order, up to 128 in 8 lanes, and
splits longer runs into halves; the splitting update's switch (docs/model.md §3) makes the last
bit matter, so the kernels sum in exactly that order.
"""

from __future__ import annotations

import numpy as np

from ..core.compiled import kernel
from ..types import FloatArray

__all__ = ["np_sum", "pairwise_sum"]

_BLOCK = 128  # numpy's PW_BLOCKSIZE


@kernel(error_model="numpy")
def _block_sum(a: FloatArray, start: int, n: int) -> float:
    """numpy's sum of one run of at most 128 float64: in order below 8, else in 8 lanes."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[start + i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = start + 8
    end = start + n - n % 8
    while i < end:
        r0, r1, r2, r3 = r0 + a[i], r1 + a[i + 1], r2 + a[i + 2], r3 + a[i + 3]
        r4, r5, r6, r7 = r4 + a[i + 4], r5 + a[i + 5], r6 + a[i + 6], r7 + a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < start + n:
        res += a[i]
        i += 1
    return res


@kernel(error_model="numpy")
def pairwise_sum(a: FloatArray, start: int, n: int) -> float:
    """``np.sum(a[start:start + n])`` as numpy adds a contiguous float64 run, bit for bit.

    numpy splits a run longer than 128 into halves (the first a multiple of 8) and adds the two
    sums; this walks the same tree with explicit stacks (numba caches no recursive function).
    """
    if n <= _BLOCK:
        return _block_sum(a, start, n)
    runs = np.empty((128, 3), dtype=np.int64)  # (start, length, halves done): depth <= 63
    sums = np.empty(128)
    runs[0, 0], runs[0, 1], runs[0, 2] = start, n, 0
    top, done = 1, 0
    while top > 0:
        top -= 1
        lo, size, ready = runs[top, 0], runs[top, 1], runs[top, 2]
        if size <= _BLOCK:
            sums[done] = _block_sum(a, lo, size)
            done += 1
        elif ready:
            done -= 1
            sums[done - 1] = sums[done - 1] + sums[done]
        else:
            half = size // 2
            half -= half % 8
            runs[top, 2] = 1
            runs[top + 1, 0], runs[top + 1, 1], runs[top + 1, 2] = lo + half, size - half, 0
            runs[top + 2, 0], runs[top + 2, 1], runs[top + 2, 2] = lo, half, 0
            top += 3
    return sums[0]


@kernel(error_model="numpy")
def np_sum(a: FloatArray) -> float:
    """``np.sum`` of a contiguous 1-D float64 array, bit for bit."""
    return pairwise_sum(a, np.int64(0), a.shape[0])  # type: ignore[arg-type]  # a literal 0 would compile both again
