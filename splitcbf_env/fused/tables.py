"""The kernels' tables: robot models and barrier kinds as entries, chosen when numba compiles.

An entry is an instance of a :class:`~typing.NamedTuple` class whose methods are its kernels
(a robot model's in :mod:`.models`, a barrier kind's in :mod:`.barriers`). A table is a
module-level tuple of entries, walked with ``numba.literal_unroll``: each entry has its own
class, so numba compiles the loop body once per entry and calls each entry's methods directly
(inlined, as fast as a hand-written sequence; no function pointers). The functions below are the
calls the kernels make; under numba each resolves, for the entry's class, to that class's method
(:func:`numba.extending.overload`); as plain Python (``NUMBA_DISABLE_JIT=1``) it calls the method.

Adding an entry is adding a class with these methods to its table (README "Extending").
"""

from __future__ import annotations

import inspect
from typing import Any

from numba.extending import overload

__all__ = ["candidates", "control_point", "input_row", "jet", "move", "reference", "row"]

_OPTIONS: Any = {"error_model": "numpy"}


def _bare(fn: Any) -> inspect.Signature:
    """``fn``'s signature without annotations."""
    params = [p.replace(annotation=p.empty) for p in inspect.signature(fn).parameters.values()]
    return inspect.Signature(params)


def _method(stub: Any) -> Any:
    """The overload typing function that resolves ``stub`` to the entry class's method of the
    same name. numba requires the typing function and the method to have the same parameters,
    annotations included: both are given ``stub``'s, bare (the method's names must be stub's)."""
    bare = _bare(stub)

    def resolve(entry: Any, *args: Any) -> Any:
        method = getattr(entry.instance_class, stub.__name__)
        if _bare(method) != bare:
            raise TypeError(f"{entry.instance_class.__name__}.{stub.__name__} must take {bare}")
        method.__signature__ = bare
        return method

    resolve.__signature__ = bare  # type: ignore[attr-defined]
    return resolve


def candidates(kind: Any, c: Any, s: Any, e: int, i: int, ctx: Any) -> int:
    """How many objects barrier ``kind`` may write a row for at robot ``i`` of copy ``e``."""
    return int(kind.candidates(c, s, e, i, ctx))


def jet(kind: Any, c: Any, s: Any, e: int, i: int, q: int, ctx: Any) -> Any:
    """Barrier ``kind``'s candidate ``q`` at robot ``i``: ``(ok, h, dh/dp_x, dh/dp_y, dh/dt,
    d1, d2, share, weight, level, index)``; d1 is h's total rate at the velocities ``State.v``
    (zero acceleration) and d2 robot i's share of its second derivative there, the high-order
    terms (docs/model.md §9.8). Robot i's model turns it into a row (:func:`row`)."""
    return kind.jet(c, s, e, i, q, ctx)


def control_point(model: Any, c: Any, x: Any, heading: Any, i: int) -> Any:
    """The point ``(p_x, p_y)`` robot ``i`` of ``model`` is filtered at."""
    return model.control_point(c, x, heading, i)


def move(
    model: Any,
    c: Any,
    i: int,
    x0: float,
    x1: float,
    theta: float,
    v0: float,
    v1: float,
    ux: float,
    uy: float,
) -> Any:
    """One step of ``model`` from centre (x0, x1), heading theta, velocity v under the filter's
    u: ``(x0', x1', theta', mean velocity of the control point (2), the model's inputs (2),
    v' (2))``."""
    return model.move(c, i, x0, x1, theta, v0, v1, ux, uy)


def input_row(model: Any, c: Any, heading: Any, v: Any, i: int, r: int) -> Any:
    """Input row ``r`` of robot ``i`` of ``model``: ``(G_x, G_y, bound)`` of G u <= bound."""
    return model.input_row(c, heading, v, i, r)


def reference(model: Any, c: Any, i: int, ux: float, uy: float, v0: float, v1: float) -> Any:
    """The filter's reference of robot ``i`` for the reference velocity u at velocity v."""
    return model.reference(c, i, ux, uy, v0, v1)


def row(
    model: Any,
    c: Any,
    h: float,
    gx: float,
    gy: float,
    h_t: float,
    d1: float,
    d2: float,
    share: float,
) -> Any:
    """A jet's row ``(G_x, G_y, b)`` of G u <= b for ``model`` (see :func:`jet`)."""
    return model.row(c, h, gx, gy, h_t, d1, d2, share)


for _stub in (candidates, jet, control_point, move, input_row, reference, row):
    overload(_stub, inline="always", jit_options=_OPTIONS)(_method(_stub))
