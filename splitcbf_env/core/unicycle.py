"""Unicycle robots filtered through a look-ahead point (docs/dynamics.md, docs/model.md §9).

A unicycle has centre x, heading theta and inputs (v, omega), |v| <= v_max, |omega| <= omega_max.
The filter runs on the look-ahead point p = x + l e(theta), e(theta) = (cos theta, sin theta),
whose velocity p' = R(theta) (v, l omega) is a single integrator in p (the near-identity map the
Robotarium uses).

**Exact step.** With (v, omega) held constant over a step of length dt and a = omega dt,

    x[k+1] = x[k] + v dt sinc(a/2) e(theta + a/2),   theta[k+1] = theta[k] + a,
    p[k+1] - p[k] = dt sinc(a/2) R(theta + a/2) (v, l omega),    sinc(z) = sin(z) / z.

:func:`inputs_for_step` inverts the second line in closed form, so the filter's velocity u is the
look-ahead point's exact mean velocity over the step: p[k+1] = p[k] + dt u, as for a single
integrator. In the robot's frame, (X, Y) = R(theta)^T u,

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
    "arc_step",
    "heading_vector",
    "input_rows",
    "inputs_for_step",
    "point_speed",
    "polygon_radius",
    "turn_bound",
]


def _tan(z: Scalars) -> FloatArray:
    """tan of the C library (:mod:`.libm`), elementwise."""
    from .libm import tan_flat  # numba loads on first use, not when the config is imported

    a = np.asarray(z, dtype=np.float64)
    return tan_flat(a.ravel()).reshape(a.shape)[()]


def _atan2(y: FloatArray, x: FloatArray) -> FloatArray:
    """atan2 of the C library (:mod:`.libm`), elementwise with broadcasting."""
    from .libm import atan2_flat

    yy, xx = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    return atan2_flat(yy.ravel(), xx.ravel()).reshape(yy.shape)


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


def input_rows(
    heading: FloatArray,
    v_max: FloatArray,
    omega_max: FloatArray,
    lookahead: FloatArray,
    dt: float,
) -> tuple[FloatArray, FloatArray]:
    """The input polygon as six rows G u <= b in world coordinates.

    Args:
        heading: ``(B, N)``; v_max, omega_max, lookahead: ``(N,)``.

    Returns:
        ``G`` ``(B, N, 6, 2)`` and ``b`` ``(B, N, 6)``.
    """
    half, y_max = turn_bound(v_max, omega_max, lookahead, dt)
    ones, zeros = np.ones_like(half), np.zeros_like(half)
    body = np.stack(
        [
            np.stack([ones, half], -1),
            np.stack([ones, -half], -1),
            np.stack([-ones, half], -1),
            np.stack([-ones, -half], -1),
            np.stack([zeros, ones], -1),
            np.stack([zeros, -ones], -1),
        ],
        axis=-2,
    )  # (N, 6, 2) normals in the robot's frame
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    G = np.stack([c * body[..., 0] - s * body[..., 1], s * body[..., 0] + c * body[..., 1]], -1)
    b = np.stack([v_max] * 4 + [y_max] * 2, axis=-1)
    return G, np.broadcast_to(b, G.shape[:-1]).copy()


def inputs_for_step(
    u: FloatArray, heading: FloatArray, lookahead: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The constant (v, omega) whose exact step moves p by ``dt * u`` (module docstring).

    Args:
        u: mean look-ahead point velocities ``(B, N, 2)``; heading ``(B, N)``; lookahead ``(N,)``.

    Returns:
        v and omega, each ``(B, N)``.
    """
    c, s = np.cos(heading), np.sin(heading)
    fwd = c * u[..., 0] + s * u[..., 1]
    left = -s * u[..., 0] + c * u[..., 1]
    half = _atan2(left, 2.0 * lookahead / dt + fwd)
    return fwd * _x_over_tan(half) + left * half, 2.0 * half / dt


def _x_over_tan(z: FloatArray) -> FloatArray:
    """z / tan(z), 1 at z = 0."""
    safe = np.where(z == 0.0, 1.0, z)
    return np.where(z == 0.0, 1.0, safe / _tan(safe))


def arc_step(
    x: FloatArray, heading: FloatArray, v: FloatArray, omega: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Exact unicycle motion for constant (v, omega) over ``dt``: centres and headings.

    ``x`` is ``(..., 2)``; heading, v, omega are ``(...)``. The new heading is wrapped to
    (-pi, pi].
    """
    half = 0.5 * omega * dt
    move = v * dt * np.sinc(half / np.pi)  # np.sinc(z) = sin(pi z) / (pi z)
    x_new = x + move[..., None] * heading_vector(heading + half)
    turned = heading + omega * dt
    return x_new, _atan2(np.sin(turned), np.cos(turned))
