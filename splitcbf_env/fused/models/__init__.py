"""The robot-model table (docs/model.md §1, §9.4): one module, one entry, per model.

An entry (a :class:`~typing.NamedTuple` class, see :mod:`..tables`) has ``code`` (its index
here, the index of its name in ``config.DYNAMICS``), ``inputs`` (input rows per robot) and the
kernels ``control_point``, ``reference``, ``row``, ``move`` and ``input_row``; ``velocity_state``
says whether its velocity is a state (``State.v``, observed as such) rather than its last input. The kernels below walk the table and run
robot ``i``'s entry, chosen by ``Consts.model[i]``.
"""

from __future__ import annotations

from numba import literal_unroll

from ...core.compiled import kernel
from ...types import FloatArray
from .. import tables
from ..layout import Consts
from .double_integrator import DoubleIntegrator
from .single_integrator import SingleIntegrator
from .unicycle import Unicycle

__all__ = [
    "MODELS",
    "control_point",
    "input_row",
    "inputs",
    "move",
    "observed_velocity",
    "reference",
    "row",
]

MODELS = (SingleIntegrator(), Unicycle(), DoubleIntegrator())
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
    """Robot ``i``'s step (its model's ``move``)."""
    out = (x0, x1, theta, ux, uy, ux, uy, v0, v1)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            out = tables.move(model, c, i, x0, x1, theta, v0, v1, ux, uy)
    return out


@kernel(inline="always", error_model="numpy")
def reference(c: Consts, i: int, ux: float, uy: float, v0: float, v1: float) -> tuple[float, float]:
    """Robot ``i``'s filter reference for the reference velocity u (its model's ``reference``)."""
    out = (ux, uy)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            out = tables.reference(model, c, i, ux, uy, v0, v1)
    return out


@kernel(error_model="numpy")
def row(
    c: Consts,
    i: int,
    h: float,
    gx: float,
    gy: float,
    h_t: float,
    d1: float,
    d2: float,
    share: float,
) -> tuple[float, float, float]:
    """A jet's row ``(G_x, G_y, b)`` for robot ``i`` (its model's ``row``). Not inlined: its
    caller, :func:`..barriers.robot_rows`, walks the barrier table, and numba cannot nest
    ``literal_unroll``."""
    out = (-gx, -gy, h_t)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            out = tables.row(model, c, h, gx, gy, h_t, d1, d2, share)
    return out


@kernel(inline="always", error_model="numpy")
def observed_velocity(
    c: Consts, i: int, u0: float, u1: float, v0: float, v1: float
) -> tuple[float, float]:
    """Robot ``i``'s velocity as observed: its state velocity v for a model with one
    (``velocity_state``), else its last applied velocity u."""
    out = (u0, u1)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code and model.velocity_state:
            out = (v0, v1)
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
def input_row(
    c: Consts, heading: FloatArray, v: FloatArray, i: int, r: int
) -> tuple[float, float, float]:
    """Input row ``r`` of robot ``i`` (its model's ``input_row``): ``(G_x, G_y, bound)``."""
    out = (0.0, 0.0, 0.0)
    for model in literal_unroll(MODELS):
        if c.model[i] == model.code:
            out = tables.input_row(model, c, heading, v, i, r)
    return out
