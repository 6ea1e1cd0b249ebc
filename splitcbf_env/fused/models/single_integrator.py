"""The single integrator x' = u, |u| <= v_max (paper eq. 1; docs/model.md §1): a model entry."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...core.compiled import kernel
from ...types import FloatArray
from ..layout import Consts
from ..scalars import kappa


@kernel(inline="always", error_model="numpy")
def first_order_row(
    c: Consts, h: float, gx: float, gy: float, h_t: float, share: float
) -> tuple[float, float, float]:
    """Eq. 17's row of a barrier jet: G = -dh/dp, b = share kappa(h) + dh/dt."""
    return -gx, -gy, share * kappa(c.class_k, c.gain, h) + h_t


class SingleIntegrator(NamedTuple):
    """Filtered at its centre, moved by x[k+1] = x[k] + dt u; no input rows (the speed disc
    bounds u)."""

    code: int = 0  # its index in the model table (config.DYNAMICS)
    inputs: int = 0  # input rows per robot
    velocity_state: bool = False  # its velocity is its input

    def control_point(
        model, c: Consts, x: FloatArray, heading: FloatArray, i: int
    ) -> tuple[float, float]:
        """p = x."""
        return x[i, 0], x[i, 1]

    def reference(
        model, c: Consts, i: int, ux: float, uy: float, v0: float, v1: float
    ) -> tuple[float, float]:
        """The reference velocity itself."""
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
        """Eq. 17 (:func:`first_order_row`)."""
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
        """x + dt u; the heading kept; u applied as is; no model inputs (NaN), no state v."""
        return x0 + c.dt * ux, x1 + c.dt * uy, theta, ux, uy, np.nan, np.nan, 0.0, 0.0

    def input_row(
        model, c: Consts, heading: FloatArray, v: FloatArray, i: int, r: int
    ) -> tuple[float, float, float]:
        """None (``inputs`` is 0): never called."""
        return 0.0, 0.0, 0.0
