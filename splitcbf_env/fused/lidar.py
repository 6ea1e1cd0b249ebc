"""The range sensor, compiled: each robot's lidar rays (``ObservationConfig.lidar_rays``).

Robot i casts n rays from its centre x_i at the angles theta_i + fov ((r + 1/2) / n - 1/2),
r = 0 .. n - 1 (evenly over the field of view, centred on its heading theta_i; a single
integrator's heading stays 0, the world +x axis). Each ray reads the distance to the first wall,
obstacle disc at o(t) or other robot's body disc along it, over the range R, and 1 when nothing
lies within R (0 from inside a disc). Written in the ``rays`` group of the observation
(:class:`~splitcbf_env.core.observations.ObservationLayout`, docs/model.md §9.7).
"""

from __future__ import annotations

import math

import numpy as np

from ..core.compiled import kernel
from ..types import FloatArray
from .layout import Consts

__all__ = ["ray_disc", "ray_segment", "rays"]


@kernel(error_model="numpy")
def ray_segment(
    ox: float, oy: float, dx: float, dy: float, ax: float, ay: float, bx: float, by: float
) -> float:
    """The distance along the ray o + s d (``d`` a unit vector, s >= 0) to the segment from a to
    b; inf when it misses. A segment along the ray counts at its nearer point ahead."""
    ex, ey = bx - ax, by - ay
    fx, fy = ax - ox, ay - oy
    denom = dx * ey - dy * ex
    across = fx * dy - fy * dx
    if denom == 0.0:
        if across != 0.0:
            return np.inf  # parallel, apart
        s0, s1 = fx * dx + fy * dy, (bx - ox) * dx + (by - oy) * dy
        return max(min(s0, s1), 0.0) if max(s0, s1) >= 0.0 else np.inf
    s = (fx * ey - fy * ex) / denom
    u = across / denom
    return s if s >= 0.0 and 0.0 <= u <= 1.0 else np.inf


@kernel(error_model="numpy")
def ray_disc(ox: float, oy: float, dx: float, dy: float, cx: float, cy: float, r: float) -> float:
    """The distance along the ray o + s d (``d`` a unit vector, s >= 0) to the disc of centre c
    and radius r; 0 from inside it, inf when it misses."""
    fx, fy = ox - cx, oy - cy
    far = fx * fx + fy * fy - r * r
    if far <= 0.0:
        return 0.0
    half = fx * dx + fy * dy
    disc = half * half - far
    if disc < 0.0 or half > 0.0:
        return np.inf
    return -half - math.sqrt(disc)


@kernel(error_model="numpy")
def rays(
    c: Consts, x: FloatArray, heading: FloatArray, t: float, obs: np.ndarray, col: int
) -> None:
    """Every robot's ``c.lidar_rays`` readings at centres ``x``, headings and time ``t`` (module
    docstring), as float32 in ``obs[:, col:col + n]``."""
    n_rays, reach, fov = c.lidar_rays, c.lidar_range, c.lidar_fov
    centre, velocity, radius = c.obstacle_center, c.obstacle_velocity, c.obstacle_radius
    a, b = c.wall_start, c.wall_end
    for i in range(x.shape[0]):
        ox, oy = x[i, 0], x[i, 1]
        for r in range(n_rays):
            angle = heading[i] + fov * ((r + 0.5) / n_rays - 0.5)
            dx, dy = math.cos(angle), math.sin(angle)
            best = reach
            for w in range(a.shape[0]):
                best = min(best, ray_segment(ox, oy, dx, dy, a[w, 0], a[w, 1], b[w, 0], b[w, 1]))
            for k in range(radius.shape[0]):
                kx, ky = centre[k, 0] + velocity[k, 0] * t, centre[k, 1] + velocity[k, 1] * t
                best = min(best, ray_disc(ox, oy, dx, dy, kx, ky, radius[k]))
            for j in range(x.shape[0]):
                if j != i:
                    best = min(best, ray_disc(ox, oy, dx, dy, x[j, 0], x[j, 1], c.radius[j]))
            obs[i, col + r] = np.float32(best / reach)
