"""The compiled filter call on a user's clock (:class:`~splitcbf_env.filter.SafetyFilter`).

:func:`filter_at` runs, in one compiled call, the second half of Algorithm 1 at the positions,
headings, velocities and times the caller measured (:func:`.advance.advance_at`, eq. 9-10 with the caller's
Euler steps), then the filter of every robot for the caller's reference velocities
(:func:`.filter.filter_copy`) and the unicycle inputs that realise its answer over the scenario's
dt (:func:`.advance.move_copy`): the same kernels as the env's step.
"""

from __future__ import annotations

from ..core.compiled import kernel
from ..types import FloatArray
from .advance import advance_at, move_copy
from .filter import Rows, filter_copy
from .layout import Consts, State, Step

__all__ = ["COMPILING", "filter_at"]

COMPILING = (
    "the safety filter's kernels with numba: 2-3 minutes on an idle 2-core machine, more on a "
    "busy one"
)
"""What the first call compiles, for the notice on stderr before a cold compile."""


@kernel(error_model="numpy")
def filter_at(
    c: Consts,
    s: State,
    x: FloatArray,
    heading: FloatArray,
    v: FloatArray,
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
    ``heading``, ``v``, ``t`` with Euler steps ``dt``) or at ``s``.

    Writes ``new`` (when ``advance``) with the events of :func:`.advance.update_copy`, and
    ``out.u_filter``, ``status``, ``slack``, ``relaxed``, ``deadline_relaxed``, ``u`` and
    ``u_unicycle``; ``solver`` is :func:`.filter.filter_copy`'s (``SOLVE`` or ``OFF``; ``ROWS``
    fills ``rows`` for a backend outside, then ``NO_SOLVE`` moves with the ``out.u_filter`` it
    wrote), ``rows`` its row buffers, ``scratch`` receives the motion's centres and headings
    (not read back).
    """
    if advance:
        advance_at(c, s, x, heading, v, t, dt, out, new)
    at = new if advance else s
    for e in range(x.shape[0]):
        filter_copy(c, at, e, out, rows, False, solver)
        move_copy(c, at, e, out, scratch)
