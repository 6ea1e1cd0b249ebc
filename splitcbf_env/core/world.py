"""The task-deadline world: static parameters, batched state, and the event rules (docs/model.md §1, §8).

:class:`World` holds a scenario's constants as arrays; :class:`WorldState` is the batched,
immutable state. A single environment is the batch of one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Scenario
from ..types import BoolArray, FloatArray, IntArray
from .barriers import deadline_barrier, sq_norm
from .neighbours import near_pairs, use_grid
from .segments import closest_point
from .splitting import init_alpha
from .unicycle import (
    heading_vector,
    point_speed,
    polygon_radius,
)

__all__ = [
    "World",
    "WorldState",
    "early_warning",
    "initial_state",
    "pick_envs",
    "select_envs",
    "serving",
]


def _arr(values: list[tuple[float, float]] | list[float], shape: tuple[int, ...]) -> FloatArray:
    return np.asarray(values, dtype=np.float64).reshape(shape)


@dataclass(frozen=True, slots=True, eq=False)
class World:
    """A scenario as arrays (N robots, M tasks, K obstacles, T targets, W walls).

    Unicycle robots (docs/dynamics.md) are filtered at their look-ahead point p = x + l e(theta);
    single integrators have l = 0, so p = x. ``speed`` is eq. 6's v (the speed at which the
    filtered point can move in every direction) and ``disc`` the filter's speed-disc radius:
    both v_max for a single integrator; for a unicycle the input polygon's inscribed radius and
    a bound on its circumradius (its six rows then bound the input, the disc never binds). A
    double integrator (docs/model.md §9.8) is filtered at its centre in its acceleration: its
    disc is a_max, its speed v_max.
    """

    scenario: Scenario
    x0: FloatArray  # (N, 2) initial positions
    radius: FloatArray  # (N,)
    v_max: FloatArray  # (N,)
    task_center: FloatArray  # (M, 2)
    task_radius: FloatArray  # (M,)
    deadline: FloatArray  # (M,)
    obstacle_center: FloatArray  # (K, 2)
    obstacle_radius: FloatArray  # (K,)
    targets: FloatArray  # (T, 2)
    obstacle_velocity: FloatArray  # (K, 2)
    unicycle: BoolArray  # (N,)
    heading0: FloatArray  # (N,) initial headings (0 for single integrators)
    omega_max: FloatArray  # (N,) (0 for single integrators)
    lookahead: FloatArray  # (N,) l (0 for single integrators)
    speed: FloatArray  # (N,) eq. 6's v
    disc: FloatArray  # (N,) speed-disc radius of the filter
    accel: FloatArray  # (N,) a_max (0 for robots other than double integrators)
    fail_at: FloatArray  # (N,) scheduled failure times (s), inf = never
    wall_start: FloatArray  # (W, 2) the walls' first ends
    wall_end: FloatArray  # (W, 2) and their second ends

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> World:
        """Build the arrays of a validated scenario."""
        s = scenario
        uni = np.array([r.is_unicycle for r in s.robots], dtype=bool)
        v_max = _arr([r.v_max for r in s.robots], (-1,))
        omega = _arr([r.omega_limit for r in s.robots], (-1,))
        look = _arr([r.look for r in s.robots], (-1,))
        speed = np.where(uni, point_speed(v_max, omega, look, s.dt), v_max)
        accel = _arr([r.accel_limit for r in s.robots], (-1,))
        disc = np.where(uni, polygon_radius(v_max, omega, look, s.dt), v_max)
        disc = np.where(accel > 0.0, accel, disc)
        fail_at = np.full(len(s.robots), np.inf)
        for failure in s.failures:
            fail_at[failure.robot] = failure.at
        return cls(
            scenario=s,
            x0=_arr([r.position for r in s.robots], (-1, 2)),
            radius=_arr([r.radius for r in s.robots], (-1,)),
            v_max=_arr([r.v_max for r in s.robots], (-1,)),
            task_center=_arr([t.center for t in s.tasks], (-1, 2)),
            task_radius=_arr([t.radius for t in s.tasks], (-1,)),
            deadline=_arr([t.deadline for t in s.tasks], (-1,)),
            obstacle_center=_arr([o.center for o in s.obstacles], (-1, 2)),
            obstacle_radius=_arr([o.radius for o in s.obstacles], (-1,)),
            targets=_arr([t.position for t in s.targets], (-1, 2)),
            obstacle_velocity=_arr([o.velocity for o in s.obstacles], (-1, 2)),
            unicycle=uni,
            heading0=_arr([r.heading or 0.0 for r in s.robots], (-1,)),
            omega_max=omega,
            lookahead=look,
            speed=speed,
            disc=disc,
            accel=accel,
            fail_at=fail_at,
            wall_start=_arr([w.start for w in s.walls], (-1, 2)),
            wall_end=_arr([w.end for w in s.walls], (-1, 2)),
        )

    @property
    def n_robots(self) -> int:
        """N."""
        return int(self.radius.shape[0])

    @property
    def n_tasks(self) -> int:
        """M."""
        return int(self.deadline.shape[0])

    @property
    def dt(self) -> float:
        """Integration step (s)."""
        return self.scenario.dt

    def obstacle_centers(self, t: FloatArray) -> FloatArray:
        """Obstacle centres o(t) = o_0 + v_o t ``(B, K, 2)`` at times ``(B,)``."""
        t = np.asarray(t, dtype=np.float64)
        return self.obstacle_center[None] + self.obstacle_velocity[None] * t[:, None, None]

    def control_points(self, x: FloatArray, heading: FloatArray) -> FloatArray:
        """The filtered points p = x + l e(theta) ``(B, N, 2)`` (p = x for single integrators)."""
        if not np.any(self.unicycle):
            return x  # l = 0 for every robot (and no trigonometry)
        return x + self.lookahead[:, None] * heading_vector(heading)

    def deadline_h(self, p: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Eq. 6 at filtered points ``(B, N, 2)`` and times ``(B,)``: h ``(B, M, N)`` and n.

        A unicycle's task disc is shrunk by its look-ahead l and its speed is ``speed``, so
        reaching the shrunk disc with p puts the centre inside the task disc.
        """
        radii = self.task_radius[:, None] - self.lookahead[None, :]
        h, n, _ = deadline_barrier(p, t, self.task_center, radii, self.deadline, self.speed)
        return h, n

    def deadline_at(self, state: WorldState) -> tuple[FloatArray, FloatArray]:
        """Eq. 6 at a state's filtered points and time: h ``(B, M, N)`` and n."""
        return self.deadline_h(self.control_points(state.x, state.heading), state.t)

    def clearances(
        self, x: FloatArray, t: FloatArray, heading: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Surface gaps of the bodies at centres ``(B, N, 2)`` and times ``(B,)``.

        Returns robot-robot gaps ``(B, N, N)`` (inf on the diagonal) and robot-obstacle gaps
        ``(B, N, K + W)`` to the obstacles at o(t), then the walls. With ``heading`` ``(B, N)``, the gaps of the
        filtered discs instead (radius + l about the look-ahead point, docs/dynamics.md).
        """
        if heading is None:
            p, reach = x, self.radius
        else:
            p, reach = self.control_points(x, heading), self.radius + self.lookahead
        return self.robot_gaps(p, reach), self.obstacle_gaps(p, t, reach)

    def robot_gaps(self, p: FloatArray, reach: FloatArray) -> FloatArray:
        """Surface gaps ``(B, N, N)`` of discs of radii ``reach`` ``(N,)`` at ``p`` (inf on the
        diagonal)."""
        d_rr = np.sqrt(sq_norm(p[:, :, None, :] - p[:, None, :, :]))
        gap_rr = d_rr - (reach[:, None] + reach[None, :])
        return np.where(np.eye(self.n_robots, dtype=bool), np.inf, gap_rr)

    def obstacle_gaps(self, p: FloatArray, t: FloatArray, reach: FloatArray) -> FloatArray:
        """Surface gaps ``(B, N, K + W)`` of discs of radii ``reach`` ``(N,)`` at ``p`` to o(t),
        then to the walls (walls count as obstacles, docs/model.md §9.6)."""
        o = self.obstacle_centers(t)
        d_ro = np.sqrt(sq_norm(p[:, :, None, :] - o[:, None, :, :]))
        return np.concatenate(
            [d_ro - (reach[:, None] + self.obstacle_radius), self.wall_gaps(p, reach)], axis=-1
        )

    def wall_gaps(self, p: FloatArray, reach: FloatArray) -> FloatArray:
        """Gaps ``(B, N, W)`` of discs of radii ``reach`` ``(N,)`` at ``p`` to the walls:
        distance to the segment less the radius."""
        a, b = self.wall_start, self.wall_end
        px, py = p[..., None, 0], p[..., None, 1]
        cx, cy = closest_point(px, py, a[:, 0], a[:, 1], b[:, 0], b[:, 1])
        return np.sqrt((px - cx) ** 2 + (py - cy) ** 2) - reach[:, None]

    def near_gaps(
        self, x: FloatArray, cutoff: float
    ) -> tuple[IntArray, IntArray, IntArray, FloatArray] | None:
        """Robot-robot surface gaps of the bodies at ``x`` for the pairs within ``cutoff``.

        Returns environment, robot and neighbour indices and the gaps ``(P,)`` (the entries of
        :meth:`clearances`' ``gap_rr``, computed the same way), sorted by environment, robot
        and neighbour, or ``None`` where the dense path is used (few robots or non-finite
        positions, :func:`~splitcbf_env.core.neighbours.use_grid`).
        """
        if not use_grid(x):
            return None
        env, i, j = near_pairs(x, cutoff)
        dist = np.sqrt(sq_norm(x[env, i] - x[env, j]))
        return env, i, j, dist - (self.radius[i] + self.radius[j])

    def robot_contacts(self, x: FloatArray) -> tuple[BoolArray, FloatArray]:
        """Robots in contact with another ``(B, N)`` and the smallest robot-robot gap ``(B,)``.

        The reductions of :meth:`clearances`' ``gap_rr`` at centres ``x``; from
        :data:`~splitcbf_env.core.neighbours.GRID_MIN_ROBOTS` robots on, over the pairs within
        the sensing range plus two radii (environments whose smallest gap is not certainly
        among them are computed densely).
        """
        rmax = float(np.max(self.radius, initial=0.0))
        cutoff = self.scenario.sensing.range + 2.0 * rmax
        near = self.near_gaps(x, cutoff)
        if near is None:
            gap_rr = self.robot_gaps(x, self.radius)
            return np.any(gap_rr < 0.0, axis=-1), np.min(gap_rr, axis=(1, 2), initial=np.inf)
        env, i, _, gap = near
        contact = np.zeros(x.shape[:2], dtype=bool)
        contact[env[gap < 0.0], i[gap < 0.0]] = True
        smallest = np.full(x.shape[0], np.inf)
        np.minimum.at(smallest, env, gap)
        # a pair beyond the cutoff has a gap above cutoff - 2 rmax: below that, the min is exact
        unsure = np.flatnonzero(~(smallest < cutoff - 2.0 * rmax))
        if unsure.size:
            gap_rr = self.robot_gaps(x[unsure], self.radius)
            smallest[unsure] = np.min(gap_rr, axis=(1, 2), initial=np.inf)
        return contact, smallest


@dataclass(frozen=True, slots=True, eq=False)
class WorldState:
    """Batched world state (B environments).

    Attributes:
        k: steps taken ``(B,)``; t: time in seconds ``(B,)`` (``k * dt`` in the env; a user's
            own clock through :class:`~splitcbf_env.filter.SafetyFilter`).
        x: positions ``(B, N, 2)``; alpha: splitting coefficients ``(B, M, N)``.
        satisfied, missed: task outcomes ``(B, M)``; satisfied_at (s, NaN while pending) and
        satisfied_by (robot, -1 while pending) ``(B, M)``; detected: targets found ``(B, T)``.
        h: eq. 6 barrier values at ``(x, t)`` (at the filtered points), without margin
            ``(B, M, N)``; warning: pending tasks no robot can still make, even at full speed
            ``(B, M)``.
        heading: headings ``(B, N)`` (rad; constant for single integrators).
        v: velocities ``(B, N, 2)`` of double integrators (docs/model.md §9.8; 0 for the other
            models, whose velocity is their input).
        failed: robots that have failed ``(B, N)`` (docs/model.md §9.1): they never move again,
        hold no share and never satisfy a task; fail_at: their failure times ``(B, N)`` (s, inf
        = never), scheduled or drawn at reset; a robot is failed from the first step with
        t >= fail_at.
        held: shares of robots that can no longer serve and had no serving neighbour to hand
        them to ``(B, M, N)``; always 0 without limited communication (docs/model.md §9.2).
        link_seed: seed of the link dropout draws ``(B,)``.
        targets: every copy's target positions ``(B, T, 2)`` (the scenario's unless the env
            draws them at reset, docs/model.md §9.5).
        covered: each robot's coverage grid ``(B, N, G)`` (cells of
            :func:`~splitcbf_env.core.search.cell_centers`; kept by the compiled engine, G = 0
            elsewhere; docs/model.md §9.5).
    """

    k: IntArray
    t: FloatArray
    x: FloatArray
    alpha: FloatArray
    satisfied: BoolArray
    satisfied_at: FloatArray
    satisfied_by: IntArray
    missed: BoolArray
    detected: BoolArray
    h: FloatArray
    warning: BoolArray
    heading: FloatArray
    v: FloatArray
    failed: BoolArray
    fail_at: FloatArray
    held: FloatArray
    link_seed: IntArray
    targets: FloatArray
    covered: BoolArray

    @property
    def pending(self) -> BoolArray:
        """Tasks neither satisfied nor missed ``(B, M)``."""
        return ~(self.satisfied | self.missed)

    @property
    def finished(self) -> BoolArray:
        """Nothing left to do: every task resolved and every target detected ``(B,)``."""
        return np.all(~self.pending, axis=-1) & np.all(self.detected, axis=-1)


def initial_state(
    world: World,
    x: FloatArray,
    t: FloatArray | None = None,
    heading: FloatArray | None = None,
    fail_at: FloatArray | None = None,
    link_seed: IntArray | int = 0,
    targets: FloatArray | None = None,
) -> WorldState:
    """State for positions ``(B, N, 2)`` at times ``t``; alpha by eq. 11 over the live robots.

    Args:
        world, x: the world and the start positions.
        t: times ``(B,)`` (default 0).
        heading: headings ``(B, N)``; the scenario's initial headings by default.
        fail_at: failure times ``(B, N)`` or ``(N,)`` (s, inf = never); the scenario's
            ``[[failures]]`` by default. Combine them with random ones by ``np.minimum``.
        link_seed: seed of the link dropout draws, ``(B,)`` or one for all.
        targets: target positions ``(B, T, 2)``; the scenario's by default.

    The coverage grids (``covered``, docs/model.md §9.5) start empty.
    """
    from .search import cell_centers  # core.search builds on World

    batch = x.shape[0]
    cells = cell_centers(world).shape[0]
    t = np.zeros(batch) if t is None else np.asarray(t, dtype=np.float64)
    theta = np.broadcast_to(world.heading0 if heading is None else heading, x.shape[:2])
    h, _ = world.deadline_h(world.control_points(x, theta), t)
    m, n = world.n_tasks, world.n_robots
    where = world.targets if targets is None else targets
    where = np.array(np.broadcast_to(where, (batch, *world.targets.shape)), dtype=np.float64)
    times = np.broadcast_to(world.fail_at if fail_at is None else fail_at, (batch, world.n_robots))
    failed = times <= t[:, None]
    return WorldState(
        k=np.zeros(batch, dtype=np.int64),
        t=t,
        x=np.array(x, dtype=np.float64),
        alpha=init_alpha(np.where(failed[:, None, :], -np.inf, h)),
        satisfied=np.zeros((batch, m), dtype=bool),
        satisfied_at=np.full((batch, m), np.nan),
        satisfied_by=np.full((batch, m), -1, dtype=np.int64),
        missed=np.zeros((batch, m), dtype=bool),
        detected=_detections(world, x, where, np.zeros((batch, len(world.targets)), dtype=bool)),
        h=h,
        warning=early_warning(np.ones((batch, m), dtype=bool), h, failed),
        heading=np.array(theta, dtype=np.float64),
        v=np.zeros((batch, n, 2)),
        failed=failed,
        fail_at=np.array(times, dtype=np.float64),
        held=np.zeros((batch, m, n)),
        link_seed=np.array(np.broadcast_to(link_seed, (batch,)), dtype=np.int64),
        targets=where,
        covered=np.zeros((batch, n, cells), dtype=bool),
    )


def _detections(world: World, x: FloatArray, targets: FloatArray, detected: BoolArray) -> BoolArray:
    diff = x[:, :, None, :] - targets[:, None, :, :]
    near = sq_norm(diff) <= world.scenario.sensing.detection_radius**2
    return detected | np.any(near, axis=1)


def early_warning(pending: BoolArray, h: FloatArray, failed: BoolArray | None = None) -> BoolArray:
    """Pending tasks that no live robot can still reach in time, even at full speed ``(B, M)``.

    ``failed`` ``(B, N)``: robots that cannot serve whatever their h (none by default).
    """
    live = h if failed is None else np.where(failed[:, None, :], -np.inf, h)
    return pending & (np.max(live, axis=-1) < 0.0)


def serving(state: WorldState, h: FloatArray) -> BoolArray:
    """Robots that can still serve each task ``(B, M, N)``: pending, h >= 0 and not failed."""
    return state.pending[:, :, None] & (h >= 0.0) & ~state.failed[:, None, :]


def pick_envs(mask: BoolArray, new: np.ndarray, old: np.ndarray) -> np.ndarray:
    """Per environment (leading axis), ``new`` where ``mask`` ``(B,)`` is set, else ``old``."""
    return np.where(mask.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)


def select_envs(mask: BoolArray, new: WorldState, old: WorldState) -> WorldState:
    """Per environment, ``new`` where ``mask`` ``(B,)`` is set and ``old`` elsewhere."""
    fields = WorldState.__slots__
    return WorldState(**{f: pick_envs(mask, getattr(new, f), getattr(old, f)) for f in fields})
