"""The extended class-K functions of every barrier condition (docs/model.md §3): the one table.

``ControllerConfig.class_k`` names one of :data:`CLASS_K`; the kernels receive its index and
compile :func:`kappa` (this module imports no numba, so the configuration stays light). The
paper's r^2 is not extended class-K (it is not increasing for r < 0), hence g r|r| for
``quadratic``.
"""

from __future__ import annotations

import math

__all__ = ["CLASS_K", "kappa"]

CLASS_K = ("linear", "quadratic", "cubic")
"""The class-K functions by name; a kernel's ``code`` is the index into this tuple."""


def kappa(code: int, gain: float, r: float) -> float:
    """kappa(r) of :data:`CLASS_K`'s entry ``code``: g r, g r|r| or g r^3."""
    if code == 0:
        return gain * r
    if code == 1:
        return gain * r * abs(r)
    return gain * math.pow(r, 3.0)
