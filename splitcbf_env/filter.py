"""The safety filter as an object, for a user's own simulator or robot loop (no env needed).

    f = SafetyFilter("paper_s2")              # built-in name, TOML path or Scenario
    f.reset(positions)                        # (N, 2) or (B, N, 2); None: the scenario's starts
    out = f(positions, u_nominal, t)          # out.u, out.status, out.slack, out.alpha, out.h

Each call takes the positions the robots are actually at (your dynamics, with disturbances) and
the time, updates the task outcomes and the splitting coefficients from them (eq. 9-10 with the
elapsed time as the Euler step; exactly the scenario's dt when the call comes one dt, to
rounding, after the previous one), then solves every robot's QP (eq. 19) for ``u_nominal``. The
batched environment runs the same functions (:mod:`splitcbf_env.engine`) through
:meth:`SafetyFilter.step`: one filter implementation.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Scenario, load_scenario
from .core.world import World, WorldState, initial_state, move
from .engine import StepOutput, advance, filter_velocities, step
from .safety.backend import FilterBackend
from .safety.problem import FilterResult
from .types import FloatArray, IntArray

__all__ = ["FilterOutput", "SafetyFilter"]


@dataclass(frozen=True, slots=True, eq=False)
class FilterOutput:
    """One filter call's answer; leading ``B`` axis only when the call was batched.

    Attributes:
        u: safe velocities ``(B, N, 2)``; status: :class:`~splitcbf_env.FilterStatus` codes
            ``(B, N)``; slack: each robot's largest row slack, speed units ``(B, N)``.
        alpha: splitting coefficients ``(B, M, N)``; h: eq. 6 barrier values ``(B, M, N)``.
        u_unicycle: for unicycles the inputs (v, omega) ``(B, N, 2)`` that move the look-ahead
            point by ``dt * u`` over the scenario's dt (docs/dynamics.md); NaN for single
            integrators.
        result: the full :class:`~splitcbf_env.safety.problem.FilterResult` (rows, slacks).
        state: the world state the filter keeps (task outcomes, coefficients).
    """

    u: FloatArray
    u_unicycle: FloatArray
    status: IntArray
    slack: FloatArray
    alpha: FloatArray
    h: FloatArray
    result: FilterResult
    state: WorldState


def _batched(name: str, value: object, n: int) -> tuple[FloatArray, bool]:
    """``value`` as ``(B, n, 2)`` float64 and whether it came without the batch axis."""
    arr = np.asarray(value, dtype=np.float64)
    single = arr.ndim == 2
    if single:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (n, 2):
        raise ValueError(f"{name} must have shape ({n}, 2) or (B, {n}, 2), got {arr.shape}")
    bad = ~np.all(np.isfinite(arr), axis=-1)
    if np.any(bad):
        env, robot = np.argwhere(bad)[0]
        raise ValueError(f"{name} of robot {robot} (batch {env}) is not finite: {arr[env, robot]}")
    return arr, single


class SafetyFilter:
    """The split-CBF safety filter of a scenario (see the module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        backend: a :class:`~splitcbf_env.safety.backend.FilterBackend` or its name
            (``"exact"``, ``"qpsolvers"``, ``"off"``).
    """

    def __init__(
        self, scenario: str | Path | Scenario = "paper_s1", backend: FilterBackend | str = "exact"
    ) -> None:
        """Validate the scenario and the backend once."""
        self.world = World.from_scenario(load_scenario(scenario))
        self.backend = FilterBackend.coerce(backend)
        self.state: WorldState | None = None

    def step(self, state: WorldState, u_ref: FloatArray) -> tuple[WorldState, StepOutput]:
        """One env step from ``state`` (filter, x + dt u, events, coefficients); pure."""
        return step(self.world, state, u_ref, self.backend)

    def reset(
        self,
        positions: FloatArray | None = None,
        t: float | FloatArray = 0.0,
        heading: FloatArray | None = None,
    ) -> None:
        """Start tracking robots at ``positions`` (the scenario's starts if None) at time ``t``.

        ``heading`` ``(N,)`` or ``(B, N)``: unicycle headings (the scenario's if None).
        """
        x, _ = _batched(
            "positions", self.world.x0 if positions is None else positions, self.world.n_robots
        )
        times = np.broadcast_to(np.asarray(t, float), x.shape[:1])
        self.state = initial_state(self.world, x, times, self._heading(heading, x))

    def _heading(self, heading: FloatArray | None, x: FloatArray) -> FloatArray | None:
        if heading is None:
            return None if self.state is None else self.state.heading
        theta = np.broadcast_to(np.asarray(heading, dtype=np.float64), x.shape[:2])
        if not np.all(np.isfinite(theta)):
            raise ValueError(f"heading is not finite: {theta}")
        return theta

    def __call__(
        self,
        positions: FloatArray,
        u_nominal: FloatArray,
        t: float | FloatArray,
        heading: FloatArray | None = None,
    ) -> FilterOutput:
        """Safe velocities for ``u_nominal`` at ``positions`` and time ``t`` (see module doc).

        For unicycle robots pass their ``heading`` ``(N,)`` or ``(B, N)`` (kept from the last
        call if None); ``u`` is then the look-ahead point's velocity and ``u_unicycle`` the
        (v, omega) that realise it.
        """
        n = self.world.n_robots
        x, single = _batched("positions", positions, n)
        u_nom, _ = _batched("u_nominal", u_nominal, n)
        if u_nom.shape != x.shape:
            raise ValueError(f"u_nominal has shape {u_nom.shape}, positions {x.shape}")
        times = np.broadcast_to(np.asarray(t, dtype=np.float64), x.shape[:1]).copy()
        if self.state is None or self.state.x.shape != x.shape:
            self.reset(x, times, heading)
        state = self.state
        assert state is not None
        elapsed = times - state.t
        if np.any(elapsed < 0.0):
            raise ValueError(f"time went backwards: t={times.tolist()} after {state.t.tolist()}")
        if np.any(elapsed > 0.0):
            dt = self.world.dt
            step = np.where(np.abs(elapsed - dt) <= 1e-9 * dt, dt, elapsed)
            theta = self._heading(heading, x)
            assert theta is not None
            state, _ = advance(self.world, state, x, theta, times, step[:, None, None])
        u, result = filter_velocities(self.world, state, u_nom, self.backend)
        self.state = state
        shape = x.shape[:2]
        out = FilterOutput(
            u=u,
            u_unicycle=move(self.world, state, u).u_unicycle,
            status=result.status.reshape(shape),
            slack=result.max_slack().reshape(shape),
            alpha=state.alpha,
            h=state.h,
            result=result,
            state=state,
        )
        if not single:
            return out
        return FilterOutput(
            out.u[0],
            out.u_unicycle[0],
            out.status[0],
            out.slack[0],
            out.alpha[0],
            out.h[0],
            result,
            state,
        )
