"""Coverage utility H and its gradient (paper III-B-3, eq. 13's third term).

H_i(x) = sum_p w_ip exp(-|x - p|^2 / (2 sigma^2)) over the targets p that robot i senses and that
nobody has detected yet (w_ip = 1 for those, 0 otherwise): a sum of Dirac targets seen through a
Gaussian sensor footprint of standard deviation sigma. dH/dx = -sum_p w_ip (x - p) / sigma^2 * exp(.).
"""

from __future__ import annotations

import numpy as np

from ..types import BoolArray, FloatArray

__all__ = ["coverage", "visible_targets"]


def visible_targets(
    x: FloatArray, targets: FloatArray, detected: BoolArray, sense_range: float
) -> BoolArray:
    """Targets within ``sense_range`` of each robot and not yet detected, ``(B, N, T)``."""
    diff = x[:, :, None, :] - targets[None, None, :, :]
    seen = np.sum(diff * diff, axis=-1) <= sense_range**2
    return seen & ~detected[:, None, :]


def coverage(
    x: FloatArray, targets: FloatArray, weights: BoolArray, sigma: float
) -> tuple[FloatArray, FloatArray]:
    """Return H ``(B, N)`` and dH/dx ``(B, N, 2)`` for target weights ``(B, N, T)``."""
    diff = x[:, :, None, :] - targets[None, None, :, :]
    kernel = np.exp(-np.sum(diff * diff, axis=-1) / (2.0 * sigma**2)) * weights
    grad = -np.sum(kernel[..., None] * diff, axis=2) / sigma**2
    return np.sum(kernel, axis=-1), grad
