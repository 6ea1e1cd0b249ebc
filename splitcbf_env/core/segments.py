"""Line-segment geometry of the walls (docs/model.md §9.6): closest points and distances.

:func:`closest_point` is written with numpy's element-wise functions only, so it works on floats,
on broadcast arrays (the world's gaps) and compiled (``fused/walls.py``).
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np

__all__ = ["closest_point", "segment_distance"]

T = TypeVar("T", float, np.ndarray)


def closest_point(px: T, py: T, ax: T, ay: T, bx: T, by: T) -> tuple[T, T]:
    """The point of the segment from a to b nearest to p: a + s (b - a), s clipped to [0, 1].

    The segment must have length > 0 (a validated wall has).
    """
    ex, ey = bx - ax, by - ay
    s = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
    s = np.minimum(np.maximum(s, 0.0), 1.0)
    return ax + s * ex, ay + s * ey


def segment_distance(
    p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]
) -> float:
    """The distance from point ``p`` to the segment from ``a`` to ``b``."""
    cx, cy = closest_point(p[0], p[1], a[0], a[1], b[0], b[1])
    return math.hypot(p[0] - float(cx), p[1] - float(cy))
