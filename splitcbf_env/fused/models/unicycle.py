"""The unicycle filtered through its look-ahead point (docs/model.md §9.4, docs/dynamics.md):
a model entry. The math, and the input polygon's constants, are in :mod:`splitcbf_env.core.unicycle`."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ...core.compiled import kernel
from ...types import FloatArray
from ..layout import Consts
from ..scalars import clip
from .single_integrator import first_order_row

_EPS = float(np.finfo(np.float64).eps)  # np.sinc's stand-in for 0


@kernel(error_model="numpy")
def _x_over_tan(z: float) -> float:
    """z / tan(z), 1 at z = 0."""
    return 1.0 if z == 0.0 else z / np.tan(z)


@kernel(error_model="numpy")
def _sinc(z: float) -> float:
    """``np.sinc``: sin(pi z) / (pi z), with numpy's eps stand-in at 0."""
    y = np.pi * z
    if y == 0.0:
        y = _EPS
    return np.sin(y) / y


class Unicycle(NamedTuple):
    """Centre x, heading theta, inputs (v, omega) held over a step, |v| <= v_max,
    |omega| <= omega_max; filtered at p = x + l e(theta)."""

    code: int = 1  # its index in the model table (config.DYNAMICS)
    inputs: int = 6  # input rows per robot (the polygon of core/unicycle.py)
    velocity_state: bool = False  # its point's velocity is its input

    def control_point(
        model, c: Consts, x: FloatArray, heading: FloatArray, i: int
    ) -> tuple[float, float]:
        """p = x + l e(theta)."""
        look = c.lookahead[i]
        return x[i, 0] + look * math.cos(heading[i]), x[i, 1] + look * math.sin(heading[i])

    def reference(
        model, c: Consts, i: int, ux: float, uy: float, v0: float, v1: float
    ) -> tuple[float, float]:
        """p's reference velocity itself."""
        return ux, uy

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
        """Eq. 17 at p (:func:`.single_integrator.first_order_row`)."""
        return first_order_row(c, h, gx, gy, h_t, share)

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
        """The (v, omega) whose exact arc moves p by dt u (core/unicycle.py, "Exact step"),
        clipped to the input bounds, the arc, and p's mean velocity over it."""
        dt, look = c.dt, c.lookahead[i]
        cos, sin = np.cos(theta), np.sin(theta)
        fwd = cos * ux + sin * uy
        left = -sin * ux + cos * uy
        half = np.arctan2(left, 2.0 * look / dt + fwd)
        v = clip(fwd * _x_over_tan(half) + left * half, -c.v_max[i], c.v_max[i])
        omega = clip(2.0 * half / dt, -c.omega_max[i], c.omega_max[i])
        arc = 0.5 * omega * dt
        step = v * dt * _sinc(arc / np.pi)
        n0, n1 = x0 + step * np.cos(theta + arc), x1 + step * np.sin(theta + arc)
        turned = theta + omega * dt
        heading = np.arctan2(np.sin(turned), np.cos(turned))
        p0, p1 = x0 + look * cos, x1 + look * sin
        q0, q1 = n0 + look * np.cos(heading), n1 + look * np.sin(heading)
        return n0, n1, heading, (q0 - p0) / dt, (q1 - p1) / dt, v, omega, 0.0, 0.0

    def input_row(
        model, c: Consts, heading: FloatArray, v: FloatArray, i: int, r: int
    ) -> tuple[float, float, float]:
        """Row r of the input polygon |X| + h_m |Y| <= v_max (r < 4), |Y| <= Y_max
        (core/unicycle.py, "Input polygon"): the body normal turned by theta."""
        cos, sin = math.cos(heading[i]), math.sin(heading[i])
        half = c.turn_half[i]
        bx = (1.0, 1.0, -1.0, -1.0, 0.0, 0.0)[r]
        by = (half, -half, half, -half, 1.0, -1.0)[r]
        bound = c.v_max[i] if r < 4 else c.turn_ymax[i]
        return cos * bx - sin * by, sin * bx + cos * by, bound
