"""The safety filter as an object, for a user's own simulator or robot loop (no env needed).

    f = SafetyFilter("paper_s2")              # built-in name, TOML path or Scenario
    f.reset(positions, t)                     # (N, 2) or (B, N, 2); None: the scenario's starts
    out = f(positions, u_nominal, t)          # out.u, out.status, out.slack, out.alpha, out.h

:meth:`~SafetyFilter.reset` comes first: it refuses overlapping starts, and a call before it is
refused. Each call takes the positions the robots are actually at (your dynamics, with
disturbances) and the time, updates the task outcomes and the splitting coefficients from them
(eq. 9-10 with the elapsed time as the Euler step, exactly the scenario's dt when the call comes
one dt, to rounding, after the previous one; or the call's ``dt``), then solves every robot's QP
(eq. 19) for ``u_nominal``. A call runs the env step's own kernels (:mod:`splitcbf_env.fused.user`):
one compiled call with the exact and ``off`` backends; with ``qpsolvers`` the compiled rows are
solved outside between two. The full filter result (every robot's rows,
:attr:`FilterOutput.result`) is built only when it is read (``FusedStep.filter``). A team with
double integrators passes their measured velocities (``velocity=``) at every call; their ``u``
is the safe acceleration (docs/model.md §9.8).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import Scenario, load_scenario
from .core.compiled import Entry, array_types
from .core.observations import ObservationConfig
from .core.rewards import RewardConfig
from .core.world import World, WorldState, initial_state
from .errors import UsageError
from .fused.layout import State, Step, allocate, check_input, pack, to_state, to_world_state
from .safety.backend import FilterBackend
from .safety.problem import FilterResult
from .types import FloatArray, IntArray

if TYPE_CHECKING:
    from .fused.step import FusedStep

__all__ = ["FilterOutput", "SafetyFilter"]


@dataclass(frozen=True, slots=True, eq=False)
class FilterOutput:
    """One filter call's answer; leading ``B`` axis only when the call was batched.

    Attributes:
        u: safe velocities ``(B, N, 2)`` (a double integrator's safe acceleration); status: :class:`~splitcbf_env.FilterStatus` codes
            ``(B, N)``; slack: each robot's largest row slack, speed units ``(B, N)``.
        alpha: splitting coefficients ``(B, M, N)``; h: eq. 6 barrier values ``(B, M, N)``.
        u_unicycle: for unicycles the inputs (v, omega) ``(B, N, 2)`` that move the look-ahead
            point by ``dt * u`` over the scenario's dt (docs/dynamics.md), for double
            integrators their acceleration; NaN for single integrators.
        state: the world state the filter keeps (task outcomes, coefficients).
    ``result`` (a property): the full filter result, built when first read.
    """

    u: FloatArray
    u_unicycle: FloatArray
    status: IntArray
    slack: FloatArray
    alpha: FloatArray
    h: FloatArray
    state: WorldState
    _full: Callable[[], FilterResult]

    @property
    def result(self) -> FilterResult:
        """The full :class:`~splitcbf_env.safety.problem.FilterResult` (rows, slacks), flat over
        ``B * N`` robots; built on first read (the call itself needs only the velocities)."""
        return self._full()


def _real(name: str, value: object) -> FloatArray:
    """``value`` as a new float64 array, refusing what is not real numbers (bools, complex,
    text)."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        got = repr(value) if arr.ndim == 0 else f"an array of dtype {arr.dtype}"
        raise UsageError(f"{name} must be real numbers, got {got}")
    return arr.astype(np.float64)


def _batched(name: str, value: object, n: int) -> tuple[FloatArray, bool]:
    """``value`` as ``(B, n, 2)`` float64 and whether it came without the batch axis."""
    arr = _real(name, value)
    single = arr.ndim == 2
    if single:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (n, 2):
        raise UsageError(f"{name} must have shape ({n}, 2) or (B, {n}, 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        env, robot = np.argwhere(~np.all(np.isfinite(arr), axis=-1))[0]
        raise UsageError(f"{name} of robot {robot} (batch {env}) is not finite: {arr[env, robot]}")
    return arr, single


def _per_copy(name: str, value: object, batch: int) -> FloatArray:
    """``value`` as ``(batch,)`` finite float64 (a new array): one number for every copy or one
    per copy."""
    if type(value) is float and math.isfinite(value):  # the common case, without numpy's checks
        return np.full(batch, value)
    arr = _real(name, value)
    if arr.shape not in ((), (batch,)):
        raise UsageError(f"{name} must be a number or have shape ({batch},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise UsageError(f"{name} must be finite, got {arr.tolist()}")
    out = np.empty(batch)
    out[...] = arr
    return out


def _check_no_overlap(world: World, state: WorldState) -> None:
    """Refuse starts where two robots overlap or a robot is inside an obstacle at o(t) or a wall.

    Bodies, and for unicycles also the filtered discs (radius + look-ahead about the look-ahead
    point, docs/dynamics.md), as the scenario's own starts are checked.
    """
    views: list[tuple[FloatArray | None, str]] = [(None, "")]
    if np.any(world.unicycle):
        views.append((state.heading, " (look-ahead discs)"))
    for heading, where in views:
        gap_rr, gap_ro = world.clearances(state.x, state.t, heading)
        if np.any(gap_rr < 0.0):
            env, i, j = np.argwhere(gap_rr < 0.0)[0]
            raise UsageError(
                f"positions: robots {i} and {j} overlap{where} (batch {env}): surface gap "
                f"{gap_rr[env, i, j]:.6g}"
            )
        if np.any(gap_ro < 0.0):
            env, i, k = np.argwhere(gap_ro < 0.0)[0]
            n_obs = world.obstacle_radius.shape[0]
            what = f"obstacle {k}" if k < n_obs else f"wall {k - n_obs}"
            raise UsageError(
                f"positions: robot {i} is inside {what}{where} at t = {state.t[env]:.6g} "
                f"(batch {env}): surface gap {gap_ro[env, i, k]:.6g}"
            )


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
        self._double = bool(np.any(self.world.accel > 0.0))
        self.backend = FilterBackend.coerce(backend)
        self.state: WorldState | None = None
        self._compiled: _Compiled | None = None

    def reset(
        self,
        positions: FloatArray | None = None,
        t: float | FloatArray = 0.0,
        heading: FloatArray | None = None,
        velocity: FloatArray | None = None,
    ) -> None:
        """Start tracking robots at ``positions`` (the scenario's starts if None) at time ``t``.

        ``t``: one time or one per copy ``(B,)``; ``heading`` ``(N,)`` or ``(B, N)``: unicycle
        headings (the scenario's if None); ``velocity`` ``(N, 2)`` or ``(B, N, 2)``: double
        integrators' velocities (at rest if None). Raises
        :class:`~splitcbf_env.errors.UsageError` naming the robots when two overlap or one is
        inside an obstacle at o(t).
        """
        x, _ = _batched(
            "positions", self.world.x0 if positions is None else positions, self.world.n_robots
        )
        times = _per_copy("t", t, x.shape[0])
        theta = self.world.heading0 if heading is None else self._heading(heading, x)
        state = initial_state(self.world, x, times, theta)
        if velocity is not None:
            state = replace(state, v=self._velocity(velocity, x))
        _check_no_overlap(self.world, state)
        self.state = state

    def _heading(self, heading: object, x: FloatArray) -> FloatArray:
        """``heading`` as ``(B, N)`` finite float64 for positions ``x`` ``(B, N, 2)``."""
        theta = _real("heading", heading)
        n = self.world.n_robots
        if theta.shape not in ((n,), x.shape[:2]):
            raise UsageError(f"heading must have shape ({n},) or {x.shape[:2]}, got {theta.shape}")
        if not np.all(np.isfinite(theta)):
            raise UsageError(f"heading is not finite: {theta.tolist()}")
        return np.broadcast_to(theta, x.shape[:2])

    def _velocity(self, velocity: object, x: FloatArray) -> FloatArray:
        """``velocity`` as ``(B, N, 2)`` finite float64 for positions ``x``: a double
        integrator's state; every other robot's must be 0 (its velocity is its filtered input)."""
        v, _ = _batched("velocity", velocity, self.world.n_robots)
        if v.shape[0] not in (1, x.shape[0]):
            raise UsageError(f"velocity has shape {v.shape}, positions {x.shape}")
        v = np.broadcast_to(v, x.shape)
        moving = np.any(v != 0.0, axis=(0, 2)) & ~(self.world.accel > 0.0)
        if np.any(moving):
            raise UsageError(
                f"velocity: robots {np.flatnonzero(moving).tolist()} are not double integrators "
                "(their velocity is their filtered input): give them 0"
            )
        return np.array(v)

    def __call__(
        self,
        positions: FloatArray,
        u_nominal: FloatArray,
        t: float | FloatArray,
        heading: FloatArray | None = None,
        dt: float | FloatArray | None = None,
        velocity: FloatArray | None = None,
    ) -> FilterOutput:
        """Safe velocities for ``u_nominal`` at ``positions`` and time ``t`` (see module doc).

        ``t``: one time or one per copy ``(B,)``, never before the previous call's. For unicycle
        robots pass their ``heading`` ``(N,)`` or ``(B, N)`` (kept from the last call if None);
        ``u`` is then the look-ahead point's velocity and ``u_unicycle`` the (v, omega) that
        realise it. ``dt`` (s, > 0; one or one per copy): the Euler step of eq. 9-10 for the
        copies whose time advanced, instead of the elapsed time. A team with double integrators
        passes their measured ``velocity`` ``(N, 2)`` or ``(B, N, 2)`` at every call (0 for its
        other robots); ``u`` is then their safe acceleration (docs/model.md §9.8: the tracking
        law's reference from ``u_nominal``, filtered) and ``u_unicycle`` that acceleration too.
        Raises ``RuntimeError`` before :meth:`reset` and
        :class:`~splitcbf_env.errors.UsageError` naming a bad argument.
        """
        if self.state is None:
            raise RuntimeError("SafetyFilter: call reset(positions, t) before the first call")
        state = self.state
        n = self.world.n_robots
        x, single = _batched("positions", positions, n)
        if x.shape != state.x.shape:
            raise UsageError(f"positions have shape {x.shape}, but reset tracks {state.x.shape}")
        u_nom, _ = _batched("u_nominal", u_nominal, n)
        if u_nom.shape != x.shape:
            raise UsageError(f"u_nominal has shape {u_nom.shape}, positions {x.shape}")
        times = _per_copy("t", t, x.shape[0])
        theta = state.heading if heading is None else self._heading(heading, x)
        if velocity is not None:
            vel = self._velocity(velocity, x)
        elif self._double:
            raise UsageError("velocity is required: the team has double integrators")
        else:
            vel = state.v
        step_dt = None if dt is None else _per_copy("dt", dt, x.shape[0])
        if step_dt is not None and any(d <= 0.0 for d in step_dt.tolist()):
            raise UsageError(f"dt must be > 0, got {step_dt.tolist()}")
        elapsed = (times - state.t).tolist()  # a few copies: Python floats beat numpy's calls
        if any(e < 0.0 for e in elapsed):
            raise UsageError(f"time went backwards: t={times.tolist()} after {state.t.tolist()}")
        euler = None
        if any(e > 0.0 for e in elapsed):
            if step_dt is None:
                one = self.world.dt
                euler = np.array([one if abs(e - one) <= 1e-9 * one else e for e in elapsed])
            else:
                steps = step_dt.tolist()
                euler = np.array(
                    [d if e > 0.0 else 0.0 for e, d in zip(elapsed, steps, strict=True)]
                )
        if euler is None and not (
            np.array_equal(x, state.x)
            and np.array_equal(theta, state.heading)
            and np.array_equal(vel, state.v)
        ):  # moved without time passing: events at the new state, eq. 10 with a zero step
            euler = np.zeros(x.shape[0])
        if self._compiled is None:
            self._compiled = _Compiled(self.world, self.backend)
        compiled = self._compiled
        new_state, out = compiled(state, x, theta, vel, times, euler, u_nom)
        check_input(out.status, out.u_ref, new_state)
        self.state = new_state
        u_ref = out.u_ref  # the call's own copy of u_nominal, for the full result

        def view(a: np.ndarray) -> np.ndarray:  # without the batch axis when the call had none
            return a[0] if single else a

        return FilterOutput(
            u=view(out.u_filter),
            u_unicycle=view(out.u_unicycle),
            status=view(out.status),
            slack=view(out.slack),
            alpha=view(new_state.alpha),
            h=view(new_state.h),
            state=new_state,
            _full=_once(lambda: compiled.result(new_state, u_ref)),
        )


def _once(compute: Callable[[], FilterResult]) -> Callable[[], FilterResult]:
    """``compute``, called on the first call only (cheaper to build than ``functools.cache``)."""
    done: list[FilterResult] = []

    def result() -> FilterResult:
        if not done:
            done.append(compute())
        return done[0]

    return result


def _filter_key(args: tuple[Any, ...]) -> Hashable:
    """The :class:`~splitcbf_env.core.compiled.Entry` key of ``filter_at``'s arguments: the
    arrays from the caller (positions, headings, velocities, times, steps, the reference); the
    state's are the kernel's own or ``to_state``'s, always of one type."""
    return array_types((*args[2:7], args[9].u_ref))


class _Compiled:
    """The compiled call of one world and backend: its constants, and the state arrays it last
    returned."""

    def __init__(self, world: World, backend: FilterBackend) -> None:
        """Pack the world (the env's options do not matter to the filter)."""
        from .fused.filter import NO_SOLVE, OFF, ROWS, SOLVE, row_buffers  # compiled on first use
        from .fused.user import COMPILING, filter_at

        self.world, self.backend = world, backend
        self.consts = pack(
            world, velocity_mode=True, observation=ObservationConfig(), reward=RewardConfig()
        )
        self.solver = {"exact": SOLVE, "qpsolvers": ROWS, "off": OFF}[backend.name]
        self.outside = self.solver == ROWS  # qpsolvers: the rows are solved outside the kernel
        self.no_solve, self.row_buffers = NO_SOLVE, row_buffers
        self.rows = row_buffers(self.consts, 0)  # none kept: the velocities only
        self.entry = Entry(filter_at, COMPILING, _filter_key)
        self.mine: tuple[WorldState, State] | None = None
        self.spare: tuple[State, Step] | None = None  # scratch kept across calls (see __call__)
        self.last: tuple[object, ...] = ()  # the last kernel call's arguments (to time it alone)
        self.fused: FusedStep | None = None

    def result(self, state: WorldState, u_nom: FloatArray) -> FilterResult:
        """The full filter result (every robot's rows) at ``state`` for ``u_nom``."""
        return self.step().filter(state, u_nom, full=True)

    def step(self) -> FusedStep:
        """The env's compiled step of this world and backend (built on first use)."""
        if self.fused is None:
            from .fused.step import FusedStep

            self.fused = FusedStep(
                self.world,
                backend=self.backend,
                velocity_mode=True,
                observation=ObservationConfig(),
                reward=RewardConfig(),
            )
        return self.fused

    def __call__(
        self,
        state: WorldState,
        x: FloatArray,
        theta: FloatArray,
        v: FloatArray,
        times: FloatArray,
        euler: FloatArray | None,
        u_nom: FloatArray,
    ) -> tuple[WorldState, Step]:
        """The state after the call (``state`` itself when no copy's time advanced) and the
        kernel's outputs.

        New arrays each call for the state and the outputs a caller keeps (``u_ref``,
        ``u_filter``, ``u_unicycle``, ``status``, ``slack``); the motion's scratch state and the
        other outputs (events, observation buffers: no call returns them) are reused.
        """
        batch = x.shape[0]
        if self.spare is None or self.spare[0].x.shape[0] != batch:
            self.spare = allocate(self.consts, batch)
        scratch, spare = self.spare
        new = State(*map(np.empty_like, scratch)) if euler is not None else scratch
        out = spare._replace(
            u_ref=np.ascontiguousarray(u_nom),  # the call's own array (_batched copied it)
            u_filter=np.empty_like(spare.u_filter),
            u_unicycle=np.empty_like(spare.u_unicycle),
            status=np.empty_like(spare.status),
            slack=np.empty_like(spare.slack),
        )
        mine = self.mine  # the state the kernel wrote last, and its arrays
        s = mine[1] if mine is not None and mine[0] is state else to_state(state)
        advance = euler is not None
        args = (
            np.ascontiguousarray(x),
            np.ascontiguousarray(theta),
            np.ascontiguousarray(v),
            times,
            np.zeros(batch) if euler is None else euler,
        )
        rows = self.row_buffers(self.consts, batch) if self.outside else self.rows
        self.last = (self.consts, s, *args, advance, self.solver, out, new, rows, scratch)
        self.entry(*self.last)
        if advance:
            state, s = to_world_state(new), new
        if self.outside:  # the backend solves the rows, then the same motion kernel runs
            self.step().solve_rows(state, out, rows)
            self.entry(self.consts, s, *args, False, self.no_solve, out, new, rows, scratch)
        self.mine = (state, s)
        return state, out
