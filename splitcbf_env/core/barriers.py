"""The barrier values that reset-time checks and tests read (paper eq. 6, 15; docs/model.md §2, §4).

Shapes are batch-first: positions ``x`` are ``(B, N, 2)``, times ``t`` are ``(B,)``. Every barrier
returns its value ``h`` and its gradient with respect to the robot's own position.
"""

from __future__ import annotations

import numpy as np

from ..types import FloatArray

__all__ = [
    "deadline_barrier",
    "sq_norm",
]


def sq_norm(v: FloatArray) -> FloatArray:
    """``|v|^2`` over a last axis of length 2, as ``np.sum(v * v, axis=-1)`` gives it.

    Written out, since numpy's reduction over a two-entry axis costs far more than the sum.
    """
    return v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1]


def unit_and_norm(diff: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Return ``diff / |diff|`` (zero where ``diff`` is zero) and ``|diff|`` over the last axis."""
    dist = np.sqrt(sq_norm(diff))
    safe = np.where(dist > 0.0, dist, 1.0)
    return diff / safe[..., None], dist


def deadline_barrier(
    x: FloatArray,
    t: FloatArray,
    centers: FloatArray,
    radii: FloatArray,
    deadlines: FloatArray,
    v_max: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq. 6 with the corrected gradient (docs/model.md §2): h = (t_m - t) - (|x - c_m| - r_m) / v.

    Args:
        x: positions ``(B, N, 2)``; t: times ``(B,)``.
        centers ``(M, 2)``, radii ``(M,)`` or per robot ``(M, N)``, deadlines ``(M,)``: the tasks.
        v_max: top speeds ``(N,)``.

    Returns:
        ``h`` ``(B, M, N)``, the unit vectors ``n`` from task centre to robot ``(B, M, N, 2)``
        (zero for a robot exactly at a centre) and ``dh/dx = -n / v`` ``(B, M, N, 2)``.
    """
    n, dist = unit_and_norm(x[:, None, :, :] - centers[None, :, None, :])
    reach = radii.reshape(radii.shape[0], -1)[None]  # (1, M, 1) or (1, M, N)
    h = (deadlines[None, :, None] - t[:, None, None]) - (dist - reach) / v_max
    return h, n, -n / v_max[:, None]
