"""The communication graph of a step under limited communication (docs/model.md §9.2).

Robots i and j hear each other at step k when their centres are within ``range`` and the link is
not dropped. Each unordered pair draws one uniform number per step, so links are symmetric: i
hears j exactly when j hears i. The draws are counter-based (splitmix64 of seed, step and pair),
so they need no generator in the state: the same seed gives the same links, a pickled or copied
state continues identically, and batched environments draw independently of each other.
"""

from __future__ import annotations

import numpy as np

from ..config import Communication
from ..types import BoolArray, FloatArray, IntArray
from .barriers import sq_norm

__all__ = ["link_uniforms", "links"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)


def _splitmix(z: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of ``z + golden`` (uint64 arithmetic wraps modulo 2^64)."""
    z = z + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MUL1
    z = (z ^ (z >> np.uint64(27))) * _MUL2
    return z ^ (z >> np.uint64(31))


def link_uniforms(seed: IntArray, k: IntArray, n: int) -> FloatArray:
    """Uniform numbers in [0, 1) ``(B, N, N)``, one per unordered pair, symmetric.

    Args:
        seed: one seed per environment ``(B,)``; k: the step of each environment ``(B,)``.
        n: number of robots N.
    """
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    pair = (np.minimum(i, j) * n + np.maximum(i, j)).astype(np.uint64)
    with np.errstate(over="ignore"):
        z = _splitmix(np.asarray(seed).astype(np.uint64))
        z = _splitmix(z ^ np.asarray(k).astype(np.uint64))
        z = _splitmix(z[:, None, None] ^ pair[None])
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53


def links(x: FloatArray, comm: Communication, seed: IntArray, k: IntArray) -> BoolArray:
    """Who hears whom at positions ``(B, N, 2)`` and steps ``k`` ``(B,)``: ``(B, N, N)`` bools.

    Symmetric, False on the diagonal. A failed robot keeps its radio (it hands its share on).
    """
    batch, n = x.shape[:2]
    up = np.broadcast_to(~np.eye(n, dtype=bool), (batch, n, n))
    if comm.range is not None:
        d2 = sq_norm(x[:, :, None, :] - x[:, None, :, :])
        up = up & (d2 <= comm.range**2)
    if comm.dropout > 0.0:
        up = up & (link_uniforms(seed, k, n) >= comm.dropout)
    return np.asarray(up)
