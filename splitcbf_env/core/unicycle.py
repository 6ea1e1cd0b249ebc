"""Unicycle robots filtered through a look-ahead point (docs/dynamics.md, docs/model.md §9).

A unicycle has centre x, heading theta and inputs (v, omega), |v| <= v_max, |omega| <= omega_max.
The filter runs on the look-ahead point p = x + l e(theta), e(theta) = (cos theta, sin theta),
whose velocity p' = R(theta) (v, l omega) is a single integrator in p (the near-identity map the
Robotarium uses).

**Exact step.** With (v, omega) held constant over a step of length dt and a = omega dt,

    x[k+1] = x[k] + v dt sinc(a/2) e(theta + a/2),   theta[k+1] = theta[k] + a,
    p[k+1] - p[k] = dt sinc(a/2) R(theta + a/2) (v, l omega),    sinc(z) = sin(z) / z.

:mod:`splitcbf_env.fused.models.unicycle` (the model's ``move``) inverts the second line in
closed form, so the filter's velocity u is the look-ahead point's exact mean velocity over the
step: p[k+1] = p[k] + dt u, as for a single integrator. In the robot's frame, (X, Y) = R(theta)^T u,

    a / 2 = atan2(Y, 2 l / dt + X),   v = X (a/2) / tan(a/2) + Y (a/2),   omega = a / dt.

**Input polygon.** With h_m = omega_max dt / 2 and Y_max = (2 l / dt - v_max) tan(h_m),

    |X| + h_m |Y| <= v_max  (four rows),   |Y| <= Y_max  (two rows)

imply |v| <= v_max (since (a/2)/tan(a/2) <= 1 and |a/2| <= h_m) and |omega| <= omega_max (since
|a/2| <= atan(|Y| / (2 l / dt - v_max))). It needs 2 l / dt > v_max and h_m < pi / 2, which the
scenario validates. The polygon holds the disc of radius :func:`point_speed` (the speed at which
p can move in every direction).
"""

from __future__ import annotations

import numpy as np

from ..types import FloatArray

Scalars = FloatArray | float  # per-robot constants ``(N,)`` or one robot's

__all__ = [
    "heading_vector",
    "point_speed",
    "polygon_radius",
    "turn_bound",
]


def _tan(z: Scalars) -> FloatArray:
    """tan of the C library (:mod:`.libm`), elementwise."""
    from .libm import tan_flat  # numba loads on first use, not when the config is imported

    a = np.asarray(z, dtype=np.float64)
    return tan_flat(a.ravel()).reshape(a.shape)[()]


def heading_vector(heading: FloatArray) -> FloatArray:
    """e(theta) = (cos theta, sin theta), shape ``heading.shape + (2,)``."""
    return np.stack([np.cos(heading), np.sin(heading)], axis=-1)


def turn_bound(
    v_max: Scalars, omega_max: Scalars, lookahead: Scalars, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The polygon's constants h_m = omega_max dt / 2 and Y_max = (2 l / dt - v_max) tan(h_m)."""
    half = 0.5 * np.asarray(omega_max, dtype=np.float64) * dt
    return half, (2.0 * np.asarray(lookahead) / dt - v_max) * _tan(half)


def point_speed(v_max: Scalars, omega_max: Scalars, lookahead: Scalars, dt: float) -> FloatArray:
    """Radius of the largest disc in the input polygon: min(v_max / sqrt(1 + h_m^2), Y_max)."""
    half, y_max = turn_bound(v_max, omega_max, lookahead, dt)
    return np.minimum(v_max / np.sqrt(1.0 + half * half), y_max)


def polygon_radius(v_max: Scalars, omega_max: Scalars, lookahead: Scalars, dt: float) -> FloatArray:
    """An upper bound sqrt(v_max^2 + Y_max^2) on |u| over the input polygon."""
    _, y_max = turn_bound(v_max, omega_max, lookahead, dt)
    return np.sqrt(v_max * v_max + y_max * y_max)
