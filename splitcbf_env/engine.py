"""One world step in Algorithm 1's order: filter, integrate, detect events, update coefficients.

This is the only place the pieces are composed; the simulator, the PettingZoo env and the
vectorized env all call :func:`step`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from .core.communication import links
from .core.splitting import update_alpha, update_alpha_local
from .core.world import Events, World, WorldState, detect_events, serving
from .safety.assemble import assemble
from .safety.exact import solve_exact
from .safety.problem import FilterProblem, FilterResult, Status
from .types import FloatArray

__all__ = ["Backend", "FilterInputError", "StepOutput", "solve", "step"]

Backend = Literal["exact", "qpsolvers"]


class FilterInputError(ValueError):
    """The filter received non-finite data; the message names the robots and their state."""


@dataclass(frozen=True, slots=True, eq=False)
class StepOutput:
    """What one step produced.

    Attributes:
        u_ref: the reference velocities that were filtered ``(B, N, 2)`` (zero for failed
            robots).
        u: the applied (filtered) velocities ``(B, N, 2)``, exactly zero for failed robots.
        result: the filter result, flattened over ``B * N`` robots.
        events: events at the new state.
        h: eq. 6 barrier values at the new state, without margin ``(B, M, N)``.
    """

    u_ref: FloatArray
    u: FloatArray
    result: FilterResult
    events: Events
    h: FloatArray


def solve(
    world: World,
    state: WorldState,
    u_ref: FloatArray,
    backend: Backend = "exact",
    solver: str = "osqp",
) -> FilterResult:
    """Assemble and solve the filter QPs of every robot for ``u_ref`` ``(B, N, 2)``."""
    problem = assemble(world, state, u_ref)
    if backend == "exact":
        return solve_exact(problem)
    if backend == "qpsolvers":
        from .safety.qp_backend import solve_qpsolvers

        return solve_qpsolvers(problem, solver)
    raise ValueError(f"unknown backend {backend!r}; use 'exact' or 'qpsolvers'")


def _check(result: FilterResult, state: WorldState, n: int) -> None:
    bad = np.flatnonzero(result.status == Status.INVALID_INPUT)
    if bad.size:
        env, robot = divmod(int(bad[0]), n)
        raise FilterInputError(
            f"non-finite filter input for robot {robot} of env {env} at step {state.k[env]}: "
            f"u_ref={result.problem.u_ref[bad[0]].tolist()}, x={state.x[env, robot].tolist()}"
        )


def _switched_off(u: FloatArray, v_max: FloatArray) -> FilterResult:
    """The result reported when the filter is off: status ``off``, no rows, no slack."""
    p = u.shape[0]
    empty = np.zeros((p, 0))
    problem = FilterProblem(
        u_ref=u,
        v_max=v_max.reshape(-1).copy(),
        G=np.zeros((p, 0, 2)),
        b=empty,
        valid=empty.astype(bool),
        kind=empty.astype(np.int64),
        index=empty.astype(np.int64),
        weight=empty,
        level=empty.astype(np.int64),
    )
    return FilterResult(
        u=u, status=np.full(p, Status.OFF), slack=empty, relaxed=empty.astype(bool), problem=problem
    )


def step(
    world: World,
    state: WorldState,
    u_ref: FloatArray,
    backend: Backend = "exact",
    solver: str = "osqp",
    safety_filter: bool = True,
) -> tuple[WorldState, StepOutput]:
    """Advance every environment by one step.

    Args:
        world: the static world.
        state: the current state (B environments).
        u_ref: reference velocities ``(B, N, 2)`` (eq. 13's u* or a policy's proposal).
        backend, solver: which solver runs the filter.
        safety_filter: ``False`` applies ``u_ref`` clipped to the speed disc and solves nothing
            (ablations only); the result's status is then ``off``.

    A failed robot (``state.failed``) gets a zero reference and no rows, and its applied
    velocity is set to exactly zero whatever the backend returns (docs/model.md §9.1).
    """
    batch, n = state.x.shape[:2]
    stopped = state.failed[..., None]
    u_ref = np.where(stopped, 0.0, np.asarray(u_ref, dtype=np.float64))
    if safety_filter:
        result = solve(world, state, u_ref, backend, solver)
        _check(result, state, n)
        u = result.u.reshape(batch, n, 2)
    else:
        if not np.all(np.isfinite(u_ref)):
            raise FilterInputError("non-finite reference velocity with the filter off")
        speed = np.sqrt(np.sum(u_ref**2, axis=-1, keepdims=True))
        v = world.v_max[:, None]
        u = u_ref * np.minimum(1.0, v / np.where(speed > 0.0, speed, 1.0))
        result = _switched_off(u.reshape(-1, 2), np.broadcast_to(world.v_max, (batch, n)))
    u = np.where(stopped, 0.0, u)
    new_state, events = detect_events(world, state, state.x + world.dt * u)
    h = events.h
    new_state = _update_coefficients(world, state, new_state, h)
    return new_state, StepOutput(u_ref=u_ref, u=u, result=result, events=events, h=h)


def _update_coefficients(
    world: World, state: WorldState, new_state: WorldState, h: FloatArray
) -> WorldState:
    """Eq. 9-10 at the new state: global (docs/model.md §3) or over the links (§9.2)."""
    ctrl = world.scenario.controller
    comm = world.scenario.communication
    active = serving(new_state, h)
    floor = ctrl.floor_share if ctrl.protocol == "handover" else 0.0
    if comm is None:
        alpha = update_alpha(state.alpha, h, active, ctrl.beta, world.dt, floor)
        return replace(new_state, alpha=alpha)
    link = links(new_state.x, comm, new_state.link_seed, new_state.k)
    alpha, held = update_alpha_local(
        state.alpha, state.held, h, active, link, ctrl.beta, world.dt, floor
    )
    pending = new_state.pending[:, :, None]
    return replace(
        new_state, alpha=np.where(pending, alpha, 0.0), held=np.where(pending, held, 0.0)
    )
