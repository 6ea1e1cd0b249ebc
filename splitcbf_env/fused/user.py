"""The compiled filter call on a user's clock (:class:`~splitcbf_env.filter.SafetyFilter`).

:func:`filter_at` runs, in one compiled call, the second half of Algorithm 1 at the positions,
headings and times the caller measured (:func:`.advance.advance_at`, eq. 9-10 with the caller's
Euler steps), then the filter of every robot for the caller's reference velocities
(:func:`.filter.filter_copy`) and the unicycle inputs that realise its answer over the scenario's
dt (:func:`.advance.move_copy`): the same kernels as the env's step.

:class:`Entry` calls a kernel without numba's per-call typing of its arguments, which for the
named tuples of arrays costs far more than the kernel itself at small batches.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..core.compiled import kernel
from ..types import FloatArray
from .advance import advance_at, move_copy
from .filter import Rows, filter_copy
from .layout import Consts, State, Step

__all__ = ["COMPILING", "Entry", "filter_at"]

COMPILING = "the safety filter's kernels with numba: about 25 s on an idle machine, more when busy"
"""What the first call compiles, for the notice on stderr before a cold compile."""


@kernel(error_model="numpy")
def filter_at(
    c: Consts,
    s: State,
    x: FloatArray,
    heading: FloatArray,
    t: FloatArray,
    dt: FloatArray,
    advance: bool,
    solver: int,
    out: Step,
    new: State,
    rows: Rows,
    scratch: State,
) -> None:
    """Filter ``out.u_ref`` ``(B, N, 2)`` at ``new`` (``advance``: ``s`` advanced to ``x``,
    ``heading``, ``t`` with Euler steps ``dt``) or at ``s``.

    Writes ``new`` (when ``advance``) with the events of :func:`.advance.update_copy`, and
    ``out.u_filter``, ``status``, ``slack``, ``relaxed``, ``deadline_relaxed``, ``u`` and
    ``u_unicycle``; ``solver`` is :func:`.filter.filter_copy`'s (``SOLVE`` or ``OFF``; ``ROWS``
    fills ``rows`` for a backend outside, then ``NO_SOLVE`` moves with the ``out.u_filter`` it
    wrote), ``rows`` its row buffers, ``scratch`` receives the motion's centres and headings
    (not read back).
    """
    if advance:
        advance_at(c, s, x, heading, t, dt, out, new)
    at = new if advance else s
    for e in range(x.shape[0]):
        filter_copy(c, at, e, out, rows, False, solver)
        move_copy(c, at, e, out, scratch)


class Entry:
    """A kernel's compiled entry for the argument types of its first call.

    The first call goes through the dispatcher (which compiles or loads the kernel and types the
    arguments); later calls go straight to the compiled code of that signature, so they must
    pass arguments of the same types: arrays of the same dtype, dimensions and C layout.
    """

    def __init__(self, dispatcher: Any) -> None:
        """Wrap a ``kernel``-decorated function."""
        self.dispatcher = dispatcher
        self._entry: Callable[..., Any] | None = None

    def __call__(self, *args: Any) -> Any:
        """Call the kernel with ``args``."""
        if self._entry is not None:
            return self._entry(*args)
        result = self.dispatcher(*args)
        if not hasattr(self.dispatcher, "overloads"):  # a plain function (NUMBA_DISABLE_JIT=1)
            self._entry = self.dispatcher
            return result
        types = tuple(self.dispatcher.typeof_pyval(a) for a in args)
        self._entry = self.dispatcher.overloads[types].entry_point
        return result
