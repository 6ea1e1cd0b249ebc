"""The double integrator x'' = a, |a| <= a_max, |x'| <= v_max (docs/model.md §9.8): a model entry.

Its state adds the velocity v (``State.v``); the filter's decision variable is the acceleration,
held over a step and integrated exactly. Every barrier has relative degree 2: a jet becomes the
high-order row of :meth:`DoubleIntegrator.row`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ...types import FloatArray
from ..layout import Consts


class DoubleIntegrator(NamedTuple):
    """Filtered at its centre in its acceleration; one input row, the speed bound."""

    code: int = 2  # its index in the model table (config.DYNAMICS)
    inputs: int = 1  # input rows per robot: the speed row
    velocity_state: bool = True  # State.v, observed as the velocity

    def control_point(
        model, c: Consts, x: FloatArray, heading: FloatArray, i: int
    ) -> tuple[float, float]:
        """p = x."""
        return x[i, 0], x[i, 1]

    def reference(
        model, c: Consts, i: int, ux: float, uy: float, v0: float, v1: float
    ) -> tuple[float, float]:
        """The tracking law a_ref = k_v (u_ref - v) for the reference velocity u_ref."""
        k = c.tracking_gain
        return k * (ux - v0), k * (uy - v1)

    def row(
        model,
        c: Consts,
        h: float,
        gx: float,
        gy: float,
        h_t: float,
        d1: float,
        d2: float,
        share: float,
    ) -> tuple[float, float, float]:
        """The HOCBF row d(psi_1)/dt + k_2 psi_1 >= 0 with psi_1 = dh/dt + k_1 h:
        -dh/dp a <= share (k_1 k_2 h + (k_1 + k_2) dh/dt) + d2 (``d2`` the robot's share of
        d^2h/dt^2 at a = 0; an input row's bound)."""
        k1, k2 = c.hocbf_k1, c.hocbf_k2
        return -gx, -gy, share * (k1 * k2 * h + (k1 + k2) * d1) + d2

    def move(
        model,
        c: Consts,
        i: int,
        x0: float,
        x1: float,
        theta: float,
        v0: float,
        v1: float,
        ux: float,
        uy: float,
    ) -> tuple[float, float, float, float, float, float, float, float, float]:
        """x + dt v + dt^2/2 a, v + dt a under the acceleration a = u held over the step; the
        mean velocity v + dt/2 a applied; the input a."""
        dt = c.dt
        half = 0.5 * dt * dt
        return (
            x0 + dt * v0 + half * ux,
            x1 + dt * v1 + half * uy,
            theta,
            v0 + 0.5 * dt * ux,
            v1 + 0.5 * dt * uy,
            ux,
            uy,
            v0 + dt * ux,
            v1 + dt * uy,
        )

    def input_row(
        model, c: Consts, heading: FloatArray, v: FloatArray, i: int, r: int
    ) -> tuple[float, float, float]:
        """The speed row e_v a <= (v_lim - |v|) / dt, e_v = v / |v|, v_lim = sqrt(v_max^2 -
        (dt a_max)^2): with |a| <= a_max (and a_max dt < v_max) it keeps |v + dt a| <= v_max
        (docs/model.md §9.8). At rest it is the disc's a_x <= a_max."""
        speed = math.sqrt(v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1])
        if speed == 0.0:
            return 1.0, 0.0, c.disc[i]
        dt, top, reach = c.dt, c.v_max[i], c.dt * c.disc[i]
        limit = math.sqrt(top * top - reach * reach)
        return v[i, 0] / speed, v[i, 1] / speed, (limit - speed) / dt
