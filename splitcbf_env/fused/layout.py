"""Plain-array views of a world, its state and one step's outputs, as the compiled kernels read them.

Numba compiles functions of named tuples of arrays and scalars: :class:`Consts` holds a world's
constants (and the env's options), :class:`State` the fields of a
:class:`~splitcbf_env.core.world.WorldState` in the same order, :class:`Step` one step's outputs.
Every array of :class:`State` and :class:`Step` has the batch axis first.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .. import config
from ..core.classk import CLASS_K
from ..core.observations import FIELDS, ObservationConfig, ObservationLayout, world_frame
from ..core.rewards import RewardConfig
from ..core.search import cell_centers
from ..core.unicycle import turn_bound
from ..core.world import World, WorldState
from ..safety.problem import FilterStatus, RowKind
from ..types import IntArray

__all__ = [
    "Consts",
    "FilterInputError",
    "State",
    "Step",
    "allocate",
    "check_input",
    "pack",
    "to_state",
    "to_world_state",
]


_INVALID = int(FilterStatus.INVALID_INPUT)  # compared as a plain int: an enum member costs more


class FilterInputError(ValueError):
    """The filter received non-finite data; the message names the robots and their state."""


def check_input(status: IntArray, u_ref: np.ndarray, state: WorldState) -> None:
    """Raise :class:`FilterInputError` naming the first robot whose status is ``invalid_input``.

    ``status`` is ``(B, N)`` or flat; ``u_ref`` the references the filter saw ``(B, N, 2)``.
    """
    invalid = status == _INVALID
    if invalid.any():
        env, robot = divmod(int(np.flatnonzero(invalid)[0]), state.x.shape[1])
        raise FilterInputError(
            f"non-finite filter input for robot {robot} of env {env} at step {state.k[env]}: "
            f"u_ref={u_ref[env, robot].tolist()}, x={state.x[env, robot].tolist()}"
        )


class Consts(NamedTuple):
    """A world's constants and the env's options (N robots, M tasks, K obstacles, T targets,
    W walls)."""

    radius: np.ndarray  # (N,)
    v_max: np.ndarray  # (N,)
    speed: np.ndarray  # (N,) eq. 6's v
    disc: np.ndarray  # (N,) the filter's speed-disc radius
    lookahead: np.ndarray  # (N,) l (0 for single integrators)
    grow: np.ndarray  # (N,) the filtered disc beyond the body: l, or the pad a_max dt^2 / 2 (§9.8)
    reach: np.ndarray  # (N,) the filtered disc's radius, radius + grow
    omega_max: np.ndarray  # (N,)
    model: np.ndarray  # (N,) int64 robot-model codes (fused/models: MODELS, config.DYNAMICS)
    task_center: np.ndarray  # (M, 2)
    task_radius: np.ndarray  # (M,)
    deadline: np.ndarray  # (M,)
    deadline_key: np.ndarray  # (M,) 1e-9 * deadline / max(deadline): the rank tie-break
    obstacle_center: np.ndarray  # (K, 2) at t = 0
    obstacle_radius: np.ndarray  # (K,)
    obstacle_velocity: np.ndarray  # (K, 2)
    wall_start: np.ndarray  # (W, 2)
    wall_end: np.ndarray  # (W, 2)
    targets: np.ndarray  # (T, 2)
    dt: float
    horizon: float
    sense: float  # sensing range
    detect: float  # detection radius
    sigma: float  # coverage footprint
    class_k: int  # index into core.classk.CLASS_K
    gain: float
    margin: float  # deadline margin
    beta: float
    floor_share: float  # 0 under the paper protocol
    p1: float
    p2: float
    has_conn: bool
    conn_center: np.ndarray  # (2,) (zeros without connectivity)
    conn_radius: float
    has_comm: bool
    comm_range: float  # inf without a range
    dropout: float
    velocity_mode: bool  # action_mode == "velocity"
    teammates: int  # observation slots
    obstacles: int
    targets_slots: int
    obs_dim: int
    obs_start: np.ndarray  # (len(FIELDS),) int64: each group's first column (ObservationLayout)
    frame_center: np.ndarray  # (2,) world_frame's c0
    frame_scale: float  # world_frame's L
    r_target: float  # reward weights
    r_energy: float
    r_task: float
    r_miss: float
    r_coverage: float
    r_team: bool
    turn_half: np.ndarray  # (N,) the input polygon's h_m (core/unicycle.py: turn_bound)
    turn_ymax: np.ndarray  # (N,) the input polygon's Y_max
    cell_center: np.ndarray  # (G, 2) the coverage grid's cells (core/search.py)
    memory_slots: int  # uncovered-cell observation slots (ObservationConfig.coverage_memory)
    lidar_rays: int  # range-sensor rays (ObservationConfig.lidar_rays, 0: none)
    lidar_range: float
    lidar_fov: float  # rad
    hocbf_k1: float  # double integrators' HOCBF gains (docs/model.md §9.8)
    hocbf_k2: float
    tracking_gain: float  # k_v of a_ref = k_v (u_ref - v)


class State(NamedTuple):
    """The fields of a :class:`~splitcbf_env.core.world.WorldState`, in its order."""

    k: np.ndarray  # (B,) int64
    t: np.ndarray  # (B,)
    x: np.ndarray  # (B, N, 2)
    alpha: np.ndarray  # (B, M, N)
    satisfied: np.ndarray  # (B, M) bool
    satisfied_at: np.ndarray  # (B, M)
    satisfied_by: np.ndarray  # (B, M) int64
    missed: np.ndarray  # (B, M) bool
    detected: np.ndarray  # (B, T) bool
    h: np.ndarray  # (B, M, N)
    warning: np.ndarray  # (B, M) bool
    heading: np.ndarray  # (B, N)
    v: np.ndarray  # (B, N, 2) double integrators' velocities (0 for the other models)
    failed: np.ndarray  # (B, N) bool
    fail_at: np.ndarray  # (B, N)
    held: np.ndarray  # (B, M, N)
    link_seed: np.ndarray  # (B,) int64
    targets: np.ndarray  # (B, T, 2)
    covered: np.ndarray  # (B, N, G) bool


class Step(NamedTuple):
    """One step's outputs besides the new state (B copies)."""

    action: np.ndarray  # (B, N, 2) the clipped actions (input)
    u_ref: np.ndarray  # (B, N, 2) the reference velocities (before failed robots are zeroed)
    u_filter: np.ndarray  # (B, N, 2) the filter's velocities (zero for failed robots)
    status: np.ndarray  # (B, N) int64 FilterStatus codes
    slack: np.ndarray  # (B, N) largest row slack
    relaxed: np.ndarray  # (B, N, len(RowKind)) bool
    deadline_relaxed: np.ndarray  # (B, N, M) bool
    u: np.ndarray  # (B, N, 2) the applied velocities (Motion.u)
    u_unicycle: np.ndarray  # (B, N, 2) the model's inputs: (v, omega), a double integrator's
    # acceleration, NaN for single integrators
    satisfied: np.ndarray  # (B, M) bool: satisfied this step (Events.satisfied)
    missed: np.ndarray  # (B, M) bool: missed this step
    detected: np.ndarray  # (B, T) bool: detected this step
    collision: np.ndarray  # (B, N) bool: robot or obstacle contact after the step
    robot_collision: np.ndarray  # (B, N) bool: contact with another robot (Events')
    obstacle_collision: np.ndarray  # (B, N) bool: contact with an obstacle or a wall
    robot_clearance: np.ndarray  # (B,) smallest robot-robot surface gap (inf if none)
    obstacle_clearance: np.ndarray  # (B,) smallest robot-obstacle or -wall gap (inf if none)
    connectivity_lost: np.ndarray  # (B, N) bool: outside the connectivity disc
    failed_now: np.ndarray  # (B, N) bool: robots that failed this step (Events.failed)
    reward: np.ndarray  # (B, N)
    obs: np.ndarray  # (B, N, D) float32
    coverage_grad: np.ndarray  # (B, N, 2)


def pack(
    world: World,
    *,
    velocity_mode: bool,
    observation: ObservationConfig,
    reward: RewardConfig,
) -> Consts:
    """The constants of ``world`` and the env's options as :class:`Consts`."""
    s = world.scenario
    ctrl = s.controller
    conn, comm = s.connectivity, s.communication
    centre, scale = world_frame(world)
    deadline_max = float(np.max(world.deadline)) if world.n_tasks else 1.0
    layout = ObservationLayout.of(world, observation)
    turn_half, turn_ymax = turn_bound(world.v_max, world.omega_max, world.lookahead, world.dt)
    grow = world.lookahead + 0.5 * world.accel * s.dt * s.dt  # one of the two is 0 per model
    return Consts(
        radius=world.radius,
        v_max=world.v_max,
        speed=world.speed,
        disc=world.disc,
        lookahead=world.lookahead,
        grow=grow,
        reach=world.radius + grow,
        omega_max=world.omega_max,
        model=np.array([config.DYNAMICS.index(r.dynamics) for r in s.robots], dtype=np.int64),
        task_center=world.task_center,
        task_radius=world.task_radius,
        deadline=world.deadline,
        deadline_key=1e-9 * world.deadline / deadline_max,
        obstacle_center=world.obstacle_center,
        obstacle_radius=world.obstacle_radius,
        obstacle_velocity=world.obstacle_velocity,
        wall_start=world.wall_start,
        wall_end=world.wall_end,
        targets=world.targets,
        dt=float(s.dt),
        horizon=float(s.horizon),
        sense=float(s.sensing.range),
        detect=float(s.sensing.detection_radius),
        sigma=float(s.sensing.sigma),
        class_k=CLASS_K.index(ctrl.class_k),
        gain=float(ctrl.gain),
        margin=float(s.deadline_margin),
        beta=float(ctrl.beta),
        floor_share=float(ctrl.floor_share) if ctrl.protocol == "handover" else 0.0,
        p1=float(ctrl.p1),
        p2=float(ctrl.p2),
        has_conn=conn is not None,
        conn_center=np.asarray(conn.center if conn is not None else (0.0, 0.0), dtype=np.float64),
        conn_radius=float(conn.radius) if conn is not None else 0.0,
        has_comm=comm is not None,
        comm_range=math.inf if comm is None or comm.range is None else float(comm.range),
        dropout=0.0 if comm is None else float(comm.dropout),
        velocity_mode=velocity_mode,
        teammates=observation.teammates,
        obstacles=observation.obstacles,
        targets_slots=observation.targets,
        obs_dim=layout.size,
        obs_start=np.array([layout.slices[g].start for g in FIELDS], dtype=np.int64),
        frame_center=np.asarray(centre, dtype=np.float64),
        frame_scale=float(scale),
        r_target=float(reward.target),
        r_energy=float(reward.energy),
        r_task=float(reward.task_bonus),
        r_miss=float(reward.miss_penalty),
        r_coverage=float(reward.coverage),
        r_team=bool(reward.team),
        turn_half=np.ascontiguousarray(turn_half, dtype=np.float64),
        turn_ymax=np.ascontiguousarray(turn_ymax, dtype=np.float64),
        cell_center=cell_centers(world),
        memory_slots=observation.coverage_memory,
        lidar_rays=observation.lidar_rays,
        lidar_range=float(observation.lidar_range),
        lidar_fov=float(observation.lidar_fov),
        hocbf_k1=float(ctrl.hocbf_k1),
        hocbf_k2=float(ctrl.hocbf_k2),
        tracking_gain=float(ctrl.tracking_gain),
    )


def to_state(state: WorldState) -> State:
    """A world state's arrays, C-contiguous and writeable (a read-only array, such as a
    ``Transition``'s, is copied): one array type per field, so the kernels compile once."""
    arrays = (np.ascontiguousarray(getattr(state, f)) for f in State._fields)
    return State(*(a if a.flags.writeable else a.copy() for a in arrays))


def to_world_state(arrays: State) -> WorldState:
    """The :class:`~splitcbf_env.core.world.WorldState` of kernel arrays (same field order)."""
    return WorldState(*arrays)


def allocate(c: Consts, batch: int) -> tuple[State, Step]:
    """Fresh output arrays for a step of ``batch`` copies: the new state and the step's outputs."""
    n, m, t = c.radius.shape[0], c.deadline.shape[0], c.targets.shape[0]
    f8, b1, i8 = np.float64, np.bool_, np.int64
    state = State(
        k=np.empty(batch, i8),
        t=np.empty(batch, f8),
        x=np.empty((batch, n, 2), f8),
        alpha=np.empty((batch, m, n), f8),
        satisfied=np.empty((batch, m), b1),
        satisfied_at=np.empty((batch, m), f8),
        satisfied_by=np.empty((batch, m), i8),
        missed=np.empty((batch, m), b1),
        detected=np.empty((batch, t), b1),
        h=np.empty((batch, m, n), f8),
        warning=np.empty((batch, m), b1),
        heading=np.empty((batch, n), f8),
        v=np.empty((batch, n, 2), f8),
        failed=np.empty((batch, n), b1),
        fail_at=np.empty((batch, n), f8),
        held=np.empty((batch, m, n), f8),
        link_seed=np.empty(batch, i8),
        targets=np.empty((batch, t, 2), f8),
        covered=np.empty((batch, n, c.cell_center.shape[0]), b1),
    )
    step = Step(
        action=np.empty((batch, n, 2), f8),
        u_ref=np.empty((batch, n, 2), f8),
        u_filter=np.empty((batch, n, 2), f8),
        status=np.empty((batch, n), i8),
        slack=np.empty((batch, n), f8),
        relaxed=np.empty((batch, n, len(RowKind)), b1),
        deadline_relaxed=np.empty((batch, n, m), b1),
        u=np.empty((batch, n, 2), f8),
        u_unicycle=np.empty((batch, n, 2), f8),
        satisfied=np.empty((batch, m), b1),
        missed=np.empty((batch, m), b1),
        detected=np.empty((batch, t), b1),
        collision=np.empty((batch, n), b1),
        robot_collision=np.empty((batch, n), b1),
        obstacle_collision=np.empty((batch, n), b1),
        robot_clearance=np.empty(batch, f8),
        obstacle_clearance=np.empty(batch, f8),
        connectivity_lost=np.empty((batch, n), b1),
        failed_now=np.empty((batch, n), b1),
        reward=np.empty((batch, n), f8),
        obs=np.empty((batch, n, c.obs_dim), np.float32),
        coverage_grad=np.empty((batch, n, 2), f8),
    )
    return state, step
