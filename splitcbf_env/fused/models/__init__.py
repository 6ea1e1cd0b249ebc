"""The robot-model table (docs/model.md §1, §9.4): one module, one entry, per model.

An entry (a :class:`~typing.NamedTuple` class, see :mod:`..tables`) has ``code`` (its index
here, the index of its name in ``config.DYNAMICS``), ``inputs`` (input rows per robot) and the
kernels ``control_point``, ``move`` and ``input_row``. The kernels below walk the table and run
robot ``i``'s entry, chosen by ``Consts.model[i]``.
"""

from __future__ import annotations

from numba import literal_unroll

from ...core.compiled import kernel
from ...types import FloatArray
from .. import tables
from ..layout import Consts
from .single_integrator import SingleIntegrator
from .unicycle import Unicycle

__all__ = ["MODELS", "control_point", "input_row", "inputs", "move"]

MODELS = (SingleIntegrator(), Unicycle())
"""The entries, in the order of ``config.DYNAMICS``."""


@kernel(inline="always", error_model="numpy")
def control_point(c: Consts, x: FloatArray, heading: FloatArray, i: int) -> tuple[float, float]:
    """The point robot ``i`` is filtered at (its model's ``control_point``)."""
    px, py = x[i, 0], x[i, 1]
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            px, py = tables.control_point(model, c, x, heading, i)
    return px, py


@kernel(inline="always", error_model="numpy")
def move(
    c: Consts, i: int, x0: float, x1: float, theta: float, ux: float, uy: float
) -> tuple[float, float, float, float, float, float, float]:
    """Robot ``i``'s step (its model's ``move``)."""
    out = (x0, x1, theta, ux, uy, ux, uy)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            out = tables.move(model, c, i, x0, x1, theta, ux, uy)
    return out


@kernel(inline="always", error_model="numpy")
def inputs(c: Consts, i: int) -> int:
    """How many input rows robot ``i``'s model has."""
    count = 0
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            count = model.inputs
    return count


@kernel(inline="always", error_model="numpy")
def input_row(c: Consts, heading: FloatArray, i: int, r: int) -> tuple[float, float, float]:
    """Input row ``r`` of robot ``i`` (its model's ``input_row``): ``(G_x, G_y, bound)``."""
    row = (0.0, 0.0, 0.0)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            row = tables.input_row(model, c, heading, i, r)
    return row
