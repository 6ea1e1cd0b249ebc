"""Which solver runs the filter: one validated object, chosen once and passed down (§5, §6).

``FilterBackend("exact")`` (default) is the exact 2-D projection; ``FilterBackend("qpsolvers",
solver="osqp")`` sends every robot's QP to a named qpsolvers solver; ``FilterBackend("off")``
solves nothing and applies the reference clipped to the speed disc (ablations only).
"""

from __future__ import annotations

from dataclasses import dataclass

from .exact import solve_exact
from .problem import FilterProblem, FilterResult

__all__ = ["BACKEND_NAMES", "FilterBackend"]

BACKEND_NAMES = ("exact", "qpsolvers", "off")


@dataclass(frozen=True, slots=True)
class FilterBackend:
    """A filter backend: ``name`` in :data:`BACKEND_NAMES`, ``solver`` for ``qpsolvers``.

    Raises ``ValueError`` at construction for an unknown name or a solver qpsolvers does not
    have installed, naming the installed ones.
    """

    name: str = "exact"
    solver: str = "osqp"

    def __post_init__(self) -> None:
        if self.name not in BACKEND_NAMES:
            raise ValueError(f"backend must be one of {BACKEND_NAMES}, got {self.name!r}")
        if self.name == "qpsolvers":
            from .qp_backend import check_solver

            check_solver(self.solver)

    @classmethod
    def coerce(cls, value: FilterBackend | str) -> FilterBackend:
        """``value`` itself, or the backend named by the string ``value``."""
        if isinstance(value, FilterBackend):
            return value
        if not isinstance(value, str):
            raise TypeError(f"backend must be a FilterBackend or a name, got {value!r}")
        return cls(value)

    @property
    def active(self) -> bool:
        """Whether the filter runs at all (``False`` for ``off``)."""
        return self.name != "off"

    def solve(self, problem: FilterProblem) -> FilterResult:
        """Solve a batch of filter problems (not for ``off``, which solves nothing)."""
        if self.name == "exact":
            return solve_exact(problem)
        if self.name == "qpsolvers":
            from .qp_backend import solve_qpsolvers

            return solve_qpsolvers(problem, self.solver)
        raise ValueError("the 'off' backend solves nothing")
