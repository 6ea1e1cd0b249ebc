"""One world step in Algorithm 1's order: filter, integrate, detect events, update coefficients.

This is the only place the world step is composed: the batched environment, the simulator and
:class:`~splitcbf_env.filter.SafetyFilter` all call these functions.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .core.barriers import sq_norm
from .core.communication import links
from .core.splitting import update_alpha, update_alpha_local
from .core.world import Events, World, WorldState, detect_events, move, serving
from .safety.assemble import assemble
from .safety.backend import FilterBackend
from .safety.problem import FilterResult, FilterStatus
from .types import FloatArray, IntArray

__all__ = [
    "EXACT",
    "FilterInputError",
    "StepOutput",
    "advance",
    "check_input",
    "filter_velocities",
    "step",
]

EXACT = FilterBackend("exact")


class FilterInputError(ValueError):
    """The filter received non-finite data; the message names the robots and their state."""


@dataclass(frozen=True, slots=True, eq=False)
class StepOutput:
    """What one step produced.

    Attributes:
        u_ref: the reference velocities that were filtered ``(B, N, 2)`` (zero for failed
            robots).
        u: the applied (filtered) velocities ``(B, N, 2)``, exactly zero for failed robots; for a
            unicycle the mean velocity of its look-ahead point over the step (docs/dynamics.md).
        result: the filter result, flattened over ``B * N`` robots.
        events: events at the new state.
        u_unicycle: the unicycle inputs (v, omega) held over the step ``(B, N, 2)``, NaN for
            single integrators.
    """

    u_ref: FloatArray
    u: FloatArray
    result: FilterResult
    events: Events
    u_unicycle: FloatArray


def check_input(status: IntArray, u_ref: FloatArray, state: WorldState) -> None:
    """Raise :class:`FilterInputError` naming the first robot whose status is ``invalid_input``.

    ``status`` is ``(B, N)`` or flat; ``u_ref`` the references the filter saw ``(B, N, 2)``.
    """
    n = state.x.shape[1]
    bad = np.flatnonzero(status == FilterStatus.INVALID_INPUT)
    if bad.size:
        env, robot = divmod(int(bad[0]), n)
        raise FilterInputError(
            f"non-finite filter input for robot {robot} of env {env} at step {state.k[env]}: "
            f"u_ref={u_ref[env, robot].tolist()}, x={state.x[env, robot].tolist()}"
        )


def filter_velocities(
    world: World, state: WorldState, u_ref: FloatArray, backend: FilterBackend | str = EXACT
) -> tuple[FloatArray, FilterResult]:
    """Eq. 19 for every robot: safe velocities ``(B, N, 2)`` for ``u_ref`` and the result.

    With the ``off`` backend, ``u_ref`` is clipped to the speed disc (and a unicycle's inputs
    to their bounds when it moves) and nothing is solved. Non-finite input raises
    :class:`FilterInputError` naming the robot. For a unicycle, ``u`` is its look-ahead point's
    velocity (:func:`~splitcbf_env.core.world.move` turns it into (v, omega)). A failed robot
    (``state.failed``) gets a zero reference and no rows, and its velocity is exactly zero
    whatever the backend returns (docs/model.md §9.1).
    """
    backend = FilterBackend.coerce(backend)
    batch, n = state.x.shape[:2]
    stopped = state.failed[..., None]
    u_ref = np.where(stopped, 0.0, np.asarray(u_ref, dtype=np.float64))
    if backend.active:
        result = backend.solve(assemble(world, state, u_ref))
        check_input(result.status, u_ref, state)
        return np.where(stopped, 0.0, result.u.reshape(batch, n, 2)), result
    if not np.all(np.isfinite(u_ref)):
        raise FilterInputError("non-finite reference velocity with the filter off")
    speed = np.sqrt(sq_norm(u_ref))[..., None]
    u = u_ref * np.minimum(1.0, world.disc[:, None] / np.where(speed > 0.0, speed, 1.0))
    return u, FilterResult.switched_off(
        u.reshape(-1, 2), np.broadcast_to(world.disc, (batch, n)).reshape(-1)
    )


def advance(
    world: World,
    state: WorldState,
    x_new: FloatArray,
    heading_new: FloatArray,
    t_new: FloatArray,
    dt: float | FloatArray | None = None,
) -> tuple[WorldState, Events]:
    """Algorithm 1's second half at the new positions, headings and times: events, eq. 9-10.

    ``dt`` is the Euler step of eq. 10: the scenario's by default, or the elapsed time per
    environment ``(B, 1, 1)`` for a user's own clock.
    """
    new_state, events = detect_events(world, state, x_new, heading_new, t_new)
    step_dt = world.dt if dt is None else dt
    return _update_coefficients(world, state, new_state, step_dt), events


def _update_coefficients(
    world: World, state: WorldState, new_state: WorldState, dt: float | FloatArray
) -> WorldState:
    """Eq. 9-10 at the new state: global (docs/model.md §3) or over the links (§9.2)."""
    ctrl = world.scenario.controller
    comm = world.scenario.communication
    h = new_state.h
    active = serving(new_state, h)
    floor = ctrl.floor_share if ctrl.protocol == "handover" else 0.0
    if comm is None:
        alpha = update_alpha(state.alpha, h, active, ctrl.beta, dt, floor)
        return replace(new_state, alpha=alpha)
    link = links(new_state.x, comm, new_state.link_seed, new_state.k)
    alpha, held = update_alpha_local(state.alpha, state.held, h, active, link, ctrl.beta, dt, floor)
    pending = new_state.pending[:, :, None]
    return replace(
        new_state, alpha=np.where(pending, alpha, 0.0), held=np.where(pending, held, 0.0)
    )


def step(
    world: World, state: WorldState, u_ref: FloatArray, backend: FilterBackend | str = EXACT
) -> tuple[WorldState, StepOutput]:
    """Advance every environment by one step: filter, integrate, events, coefficients.

    Args:
        world: the static world.
        state: the current state (B environments).
        u_ref: reference velocities ``(B, N, 2)`` (eq. 13's u* or a policy's proposal).
        backend: which solver runs the filter, or its name (``off`` for ablations only).
    """
    u, result = filter_velocities(world, state, u_ref, backend)
    motion = move(world, state, u)
    t_new = np.asarray((state.k + 1) * world.dt, dtype=np.float64)
    new_state, events = advance(world, state, motion.x, motion.heading, t_new)
    return new_state, StepOutput(
        u_ref=np.where(state.failed[..., None], 0.0, np.asarray(u_ref, dtype=np.float64)),
        u=motion.u,
        result=result,
        events=events,
        u_unicycle=motion.u_unicycle,
    )
