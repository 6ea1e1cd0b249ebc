"""Scenario configuration: frozen, validated dataclasses, TOML loading and the built-ins.

A scenario is everything docs/model.md §1 calls the world (robots, tasks, obstacles, targets,
connectivity region, sensing) plus the controller constants of eq. 10 and eq. 13. Every class
validates itself at construction and raises :class:`ScenarioError` naming the offending field;
every number must be finite and inside its range in :data:`RANGES` (the README's "Scenario files"
table). What is accepted but voids a guarantee gives a :class:`ScenarioWarning`.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tomllib
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .core.classk import CLASS_K
from .core.segments import segment_distance
from .core.unicycle import point_speed

__all__ = [
    "BUILTIN_SCENARIOS",
    "MAX_NAME",
    "MAX_SPLIT_STEP",
    "MAX_STEPS",
    "RANGES",
    "Communication",
    "Connectivity",
    "ControllerConfig",
    "Failure",
    "FastObstacleWarning",
    "Obstacle",
    "Range",
    "Robot",
    "Scenario",
    "ScenarioError",
    "ScenarioWarning",
    "Sensing",
    "Target",
    "Task",
    "UnreachableTaskWarning",
    "Wall",
    "builtin_toml",
    "check_randomize",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_toml",
]

PROTOCOLS = ("handover", "paper")
DYNAMICS = ("single_integrator", "unicycle", "double_integrator")
BUILTIN_SCENARIOS = (
    "paper_s1",
    "paper_s2",
    "multi_task",
    "search",
    "crossing",
    "paper_s1_unicycle",
    "failure",
    "corridor",
    "paper_s1_double",
)


class ScenarioError(ValueError):
    """A scenario field is missing, malformed or physically impossible."""


class ScenarioWarning(UserWarning):
    """A scenario is accepted, but some guarantee of the controller cannot hold for it."""


class UnreachableTaskWarning(ScenarioWarning):
    """No robot can reach a task before its deadline even at full speed from the start."""


class FastObstacleWarning(ScenarioWarning):
    """An obstacle moves at least as fast as some robot can move away from it (docs/dynamics.md)."""


def _num(x: float) -> str:
    """``x`` as the README writes it: 1e6, 1e-6, 1e3, 10, 0.5."""
    mantissa, exponent = f"{x:.15e}".split("e")
    if abs(int(exponent)) < 3:
        return f"{x:g}"
    return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"


@dataclass(frozen=True, slots=True)
class Range:
    """The closed interval [low, high] (``[low, high)`` when ``open_high``) of a scenario number.

    ``fields`` names the fields it bounds, as the README's "Scenario files" table lists them.
    """

    low: float
    high: float
    fields: str
    open_high: bool = False

    def __str__(self) -> str:
        return f"[{_num(self.low)}, {_num(self.high)}{')' if self.open_high else ']'}"

    def __contains__(self, value: float) -> bool:
        return self.low <= value and (value < self.high if self.open_high else value <= self.high)

    def rule(self, value: float) -> str:
        """What ``value`` (outside the range) breaks, e.g. ``> 0`` or ``in [1e-6, 1e6]``."""
        if value <= 0.0 < self.low:
            return "> 0"
        if value < 0.0 == self.low:
            return ">= 0"
        if self.open_high and value >= self.high:
            return f"< {_num(self.high)}"
        return f"in {self}"


RANGES: dict[str, Range] = {
    "dt": Range(1e-6, 10.0, "`dt` (s)"),
    "duration": Range(1e-6, 1e6, "`horizon`, `tasks.deadline` (s)"),
    "time": Range(0.0, 1e6, "`deadline_margin`, `failures.at` (s)"),
    "coordinate": Range(
        -1e6, 1e6, "each coordinate of a `position`, `center`, `walls.start` or `walls.end`"
    ),
    "length": Range(1e-6, 1e6, "every `radius`, `lookahead`, `sensing.*`, `communication.range`"),
    "randomize": Range(0.0, 1e6, "the start perturbation radius `randomize` (`--randomize`)"),
    "speed": Range(1e-6, 1e6, "`v_max`"),
    "velocity": Range(-1e6, 1e6, "each component of `obstacles.velocity`"),
    "heading": Range(-1e3, 1e3, "`heading` (rad)"),
    "turn_rate": Range(1e-6, 1e6, "`omega_max` (rad/s)"),
    "acceleration": Range(1e-6, 1e6, "`a_max`"),
    "rate": Range(1e-6, 1e3, "`controller.hocbf_k1`, `hocbf_k2`, `tracking_gain` (1/s)"),
    "gain": Range(1e-6, 1e6, "`controller.p1`, `controller.gain`"),
    "weight": Range(0.0, 1e6, "`controller.p2`, `controller.p3`"),
    "beta": Range(0.0, 1e3, "`controller.beta`"),
    "floor_share": Range(0.0, 0.5, "`controller.floor_share`", open_high=True),
    "dropout": Range(0.0, 1.0, "`communication.dropout`", open_high=True),
}
"""Every scenario number lies in one of these ranges; the README's "Scenario files" table lists
them. Lengths are in the scenario's map units, times in seconds."""

MAX_STEPS = 10_000_000
"""The most integration steps ``horizon / dt`` a scenario may take."""

MAX_SPLIT_STEP = 1e5
"""The largest ``controller.beta * dt * (latest deadline)``: eq. 10's step, which keeps
sum(alpha) = 1 to 1e-11."""

MAX_NAME = 200
"""The longest scenario name, in characters (it names output folders)."""


def _show(value: object) -> str:
    """A one-line, bounded repr of ``value`` for an error message."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**20:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def _number(name: str, value: object, kind: str) -> float:
    """``value`` as a float inside ``RANGES[kind]``, or a ScenarioError naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{name} must be a number, got {_show(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{name} must be finite, got {value!r}")
    bound = RANGES[kind]
    if value not in bound:
        raise ScenarioError(f"{name} must be {bound.rule(value)}, got {_show(value)}")
    return float(value)


def check_randomize(value: object) -> float:
    """The start perturbation radius ``randomize`` as a float in ``RANGES["randomize"]``."""
    return _number("randomize", value, "randomize")


def _point(name: str, value: object, kind: str = "coordinate") -> tuple[float, float]:
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
        raise ScenarioError(f"{name} must be a pair [x, y], got {_show(value)}")
    return (_number(f"{name}[0]", value[0], kind), _number(f"{name}[1]", value[1], kind))


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


_INTERNAL = frozenset({__file__, dataclasses.__file__, "<string>"})  # "<string>": dataclass code


def _warn(message: str, category: type[ScenarioWarning]) -> None:
    """Issue the warning attributed to the first caller outside this module (and the dataclass
    machinery it goes through), so it names the user's line."""
    frame, level = sys._getframe(), 1
    while frame.f_back is not None and frame.f_code.co_filename in _INTERNAL:
        frame, level = frame.f_back, level + 1
    warnings.warn(message, category, stacklevel=level)


_ROBOT_PAIR, _OBSTACLE, _WALL = 0, 1, 2  # what :func:`_first_overlap` (or the wall check) found
_CELLS = 1 << 20  # cells per axis at most in :func:`_first_overlap` (coarser for spread teams)
_BLOCK = 1 << 20  # candidate pairs checked at once by :func:`_first_overlap`


def _first_overlap(
    centre: Sequence[tuple[float, float]],
    reach: Sequence[float],
    obstacles: Sequence[tuple[tuple[float, float], float]],
) -> tuple[int, int, int] | None:
    """The first start overlap of the discs (``centre[i]``, ``reach[i]``), as the pairwise loop
    "for each robot i: robots j > i (``math.dist < reach_i + reach_j``), then obstacles k" finds
    it: ``(i, _ROBOT_PAIR, j)``, ``(i, _OBSTACLE, k)`` or None.

    The robots are sorted into square cells at least twice the largest reach wide, so only
    pairs in neighbouring cells are candidates (about N work for a spread team); candidates
    within a relative 1e-9 of touching are decided by ``math.dist`` itself.
    """
    x, r = np.asarray(centre, dtype=np.float64), np.asarray(reach, dtype=np.float64)
    n = x.shape[0]
    o_x = np.asarray([c for c, _ in obstacles], dtype=np.float64).reshape(-1, 2)
    o_r = np.asarray([rad for _, rad in obstacles], dtype=np.float64)
    low = x.min(axis=0)
    cell = max(2.0 * float(r.max()), float(np.max(x.max(axis=0) - low)) / _CELLS)
    cells = np.minimum(np.floor((x - low) / cell), _CELLS).astype(np.int64)
    stride = _CELLS + 3  # a neighbour's key never wraps into another column
    key = (cells[:, 0] + 1) * stride + cells[:, 1] + 1
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    shifts = [dx * stride + dy for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    first = np.stack([np.searchsorted(ordered, key + d, "left") for d in shifts], axis=1)
    count = np.stack([np.searchsorted(ordered, key + d, "right") for d in shifts], axis=1) - first
    cost = np.cumsum(count.sum(axis=1) + o_r.shape[0])
    lo = 0
    while lo < n:
        hi = max(lo + 1, int(np.searchsorted(cost, cost[lo] + _BLOCK)))
        i = np.repeat(np.arange(lo, hi), count[lo:hi].sum(axis=1))
        run = count[lo:hi].ravel()
        offset = np.arange(run.sum()) - np.repeat(np.cumsum(run) - run, run)
        j = order[np.repeat(first[lo:hi].ravel(), run) + offset]
        i, j = i[j > i], j[j > i]
        near = np.hypot(*(x[i] - x[j]).T) < (r[i] + r[j]) * (1.0 + 1e-9)
        hits = [
            (a, _ROBOT_PAIR, b)
            for a, b in zip(i[near].tolist(), j[near].tolist(), strict=True)
            if math.dist(centre[a], centre[b]) < reach[a] + reach[b]
        ]
        gap = np.hypot(*(x[lo:hi, None] - o_x[None]).transpose(2, 0, 1))
        a_o, k_o = np.nonzero(gap < (r[lo:hi, None] + o_r[None]) * (1.0 + 1e-9))
        hits += [
            (a + lo, _OBSTACLE, k)
            for a, k in zip(a_o.tolist(), k_o.tolist(), strict=True)
            if math.dist(centre[a + lo], obstacles[k][0]) < reach[a + lo] + obstacles[k][1]
        ]
        if hits:
            return min(hits)
        lo = hi
    return None


@dataclass(frozen=True, slots=True)
class Robot:
    """A disc robot (docs/model.md §1, §9).

    Attributes:
        position: centre at t = 0; radius: body radius; v_max: top speed.
        dynamics: ``single_integrator`` (x' = u, |u| <= v_max) or ``unicycle`` (heading theta,
            inputs (v, omega) with |v| <= v_max, |omega| <= omega_max; docs/dynamics.md).
        heading: theta at t = 0 (rad, unicycles only; default 0).
        omega_max: turn-rate limit (rad/s, required for unicycles, unicycles only).
        lookahead: distance l of the filtered point ahead of the centre (unicycles only;
            default half the radius).
        a_max: acceleration limit (required for double integrators, x'' = a, |a| <= a_max,
            |x'| <= v_max; docs/model.md §9.8; double integrators only).
    """

    position: tuple[float, float]
    radius: float = 15.0
    v_max: float = 15.0
    dynamics: str = "single_integrator"
    heading: float | None = None
    omega_max: float | None = None
    lookahead: float | None = None
    a_max: float | None = None

    def __post_init__(self) -> None:
        _set(self, "position", _point("position", self.position))
        _set(self, "radius", _number("radius", self.radius, "length"))
        _set(self, "v_max", _number("v_max", self.v_max, "speed"))
        if self.dynamics not in DYNAMICS:
            raise ScenarioError(f"dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        if self.dynamics == "double_integrator":
            if self.a_max is None:
                raise ScenarioError("a_max is required for a double integrator")
            _set(self, "a_max", _number("a_max", self.a_max, "acceleration"))
        elif self.a_max is not None:
            raise ScenarioError(
                'a_max is for double integrators only (dynamics = "double_integrator"), got '
                f"{self.a_max!r} for a {self.dynamics.replace('_', ' ')}"
            )
        if not self.is_unicycle:
            for name in ("heading", "omega_max", "lookahead"):
                if getattr(self, name) is not None:
                    raise ScenarioError(
                        f'{name} is for unicycles only (dynamics = "unicycle"), got '
                        f"{getattr(self, name)!r} for a {self.dynamics.replace('_', ' ')}"
                    )
            return
        _set(
            self,
            "heading",
            _number("heading", 0.0 if self.heading is None else self.heading, "heading"),
        )
        if self.omega_max is None:
            raise ScenarioError("omega_max is required for a unicycle")
        _set(self, "omega_max", _number("omega_max", self.omega_max, "turn_rate"))
        look = 0.5 * self.radius if self.lookahead is None else self.lookahead
        _set(self, "lookahead", _number("lookahead", look, "length"))

    @property
    def is_unicycle(self) -> bool:
        """Whether the robot has unicycle dynamics."""
        return self.dynamics == "unicycle"

    @property
    def look(self) -> float:
        """The look-ahead distance l (0 for a single integrator)."""
        return 0.0 if self.lookahead is None else self.lookahead

    @property
    def accel_limit(self) -> float:
        """a_max (0 for robots other than double integrators)."""
        return 0.0 if self.a_max is None else self.a_max

    @property
    def omega_limit(self) -> float:
        """omega_max (0 for a single integrator)."""
        return 0.0 if self.omega_max is None else self.omega_max

    @property
    def control_point(self) -> tuple[float, float]:
        """The filtered point at t = 0: the centre, or l ahead of it for a unicycle."""
        theta = 0.0 if self.heading is None else self.heading
        return (
            self.position[0] + self.look * math.cos(theta),
            self.position[1] + self.look * math.sin(theta),
        )


@dataclass(frozen=True, slots=True)
class _Disc:
    """A disc (center, radius > 0)."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        _set(self, "center", _point("center", self.center))
        _set(self, "radius", _number("radius", self.radius, "length"))


@dataclass(frozen=True, slots=True)
class Task(_Disc):
    """Reach the open disc (center, radius) before ``deadline`` seconds (paper eq. 4-5)."""

    deadline: float

    def __post_init__(self) -> None:
        _Disc.__post_init__(self)
        _set(self, "deadline", _number("deadline", self.deadline, "duration"))


@dataclass(frozen=True, slots=True)
class Obstacle(_Disc):
    """A disc obstacle, known to a robot only within sensing range (paper III-C-2).

    ``center`` is its position at t = 0; it moves at the constant ``velocity`` (default still):
    o(t) = center + velocity t (docs/model.md §9).
    """

    velocity: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        _Disc.__post_init__(self)
        _set(self, "velocity", _point("velocity", self.velocity, "velocity"))

    @property
    def speed(self) -> float:
        """|velocity|."""
        return math.hypot(*self.velocity)


@dataclass(frozen=True, slots=True)
class Wall:
    """A still line-segment obstacle from ``start`` to ``end``, known to a robot only within
    sensing range of its centre (docs/model.md §9.6); a closed polygon is several walls."""

    start: tuple[float, float]
    end: tuple[float, float]

    def __post_init__(self) -> None:
        _set(self, "start", _point("start", self.start))
        _set(self, "end", _point("end", self.end))
        if self.start == self.end:
            raise ScenarioError(f"end must differ from start (a wall of length 0), got {self.end}")


@dataclass(frozen=True, slots=True)
class Target:
    """A point to detect; it enters the coverage utility H once sensed (paper III-B-3)."""

    position: tuple[float, float]

    def __post_init__(self) -> None:
        _set(self, "position", _point("position", self.position))


@dataclass(frozen=True, slots=True)
class Connectivity(_Disc):
    """All robots stay in the disc (center, radius) (paper III-C-1, eq. 15)."""


@dataclass(frozen=True, slots=True)
class Sensing:
    """Sensing model.

    Attributes:
        range: obstacles, teammates and targets are sensed when their surface (or point) is
            within this distance of the robot's centre.
        detection_radius: a sensed target counts as detected once a robot's centre is this close.
        footprint: standard deviation sigma of the Gaussian sensor footprint
            r(x, p) = exp(-|x - p|^2 / (2 sigma^2)) in the coverage utility H; ``None`` means
            ``range / 2``.
    """

    range: float = 100.0
    detection_radius: float = 25.0
    footprint: float | None = None

    def __post_init__(self) -> None:
        _set(self, "range", _number("range", self.range, "length"))
        _set(self, "detection_radius", _number("detection_radius", self.detection_radius, "length"))
        if self.footprint is not None:
            _set(self, "footprint", _number("footprint", self.footprint, "length"))

    @property
    def sigma(self) -> float:
        """The footprint's standard deviation."""
        return self.range / 2.0 if self.footprint is None else self.footprint


@dataclass(frozen=True, slots=True)
class Failure:
    """Robot ``robot`` (index into ``robots``) fails at the first step with t >= ``at`` seconds.

    From then on it does not move, holds no share of any task and is a static disc to the others
    (docs/model.md §9.1).
    """

    robot: int
    at: float

    def __post_init__(self) -> None:
        if isinstance(self.robot, bool) or not isinstance(self.robot, int) or self.robot < 0:
            raise ScenarioError(f"robot must be a robot index (int >= 0), got {_show(self.robot)}")
        _set(self, "at", _number("at", self.at, "time"))


@dataclass(frozen=True, slots=True)
class Communication:
    """Limited communication for the splitting update (docs/model.md §9.2).

    Attributes:
        range: robots exchange splitting weights only when their centres are within this
            distance; ``None`` means unlimited range.
        dropout: probability in [0, 1) that a link is down at a given step (one seeded draw per
            pair of robots and step, so links are symmetric).
    """

    range: float | None = None
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if self.range is not None:
            _set(self, "range", _number("range", self.range, "length"))
        _set(self, "dropout", _number("dropout", self.dropout, "dropout"))


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Constants of the cost (eq. 13), class-K function and splitting protocol (eq. 9-10).

    Attributes:
        p1, p2, p3: weights of energy, deadline progress and coverage in eq. 13 (p1 > 0).
        beta: gain of the coefficient update eq. 10.
        class_k: extended class-K function: ``linear`` g r, ``quadratic`` g r|r|, ``cubic`` g r^3.
        gain: the class-K gain g.
        protocol: ``handover`` (default, docs/model.md §3 "Hand-over") or ``paper`` (eq. 9-10 with the
            invariant fixes only).
        floor_share: share kept by the two robots with the largest h under ``handover``.
        hocbf_k1, hocbf_k2: the high-order CBF gains of double integrators (psi_1 = dh/dt +
            k_1 h, d(psi_1)/dt + k_2 psi_1 >= 0; docs/model.md §9.8).
        tracking_gain: k_v of a double integrator's reference a_ref = k_v (u_ref - v).
    """

    p1: float = 0.5
    p2: float = 3.0
    p3: float = 0.0
    beta: float = 0.05
    class_k: str = "linear"
    gain: float = 1.0
    protocol: str = "handover"
    floor_share: float = 0.05
    hocbf_k1: float = 2.0
    hocbf_k2: float = 2.0
    tracking_gain: float = 4.0

    def __post_init__(self) -> None:
        _set(self, "p1", _number("p1", self.p1, "gain"))
        _set(self, "p2", _number("p2", self.p2, "weight"))
        _set(self, "p3", _number("p3", self.p3, "weight"))
        _set(self, "beta", _number("beta", self.beta, "beta"))
        _set(self, "gain", _number("gain", self.gain, "gain"))
        if self.class_k not in CLASS_K:
            raise ScenarioError(f"class_k must be one of {CLASS_K}, got {self.class_k!r}")
        if self.protocol not in PROTOCOLS:
            raise ScenarioError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        _set(self, "floor_share", _number("floor_share", self.floor_share, "floor_share"))
        for name in ("hocbf_k1", "hocbf_k2", "tracking_gain"):
            _set(self, name, _number(name, getattr(self, name), "rate"))


@dataclass(frozen=True, slots=True)
class Scenario:
    """A complete, validated scenario. Times in seconds, lengths and speeds in the paper's units.

    Attributes:
        name: identifier used for output folders.
        dt: integration step; horizon: episode length (horizon >= dt, at most
            :data:`MAX_STEPS` steps).
        deadline_margin: the barrier is enforced on h - (margin + dt) (docs/model.md §2), so
            while no deadline row is relaxed tasks finish at least this long before their
            deadlines.
        failures: scheduled robot failures, at most one per robot (docs/model.md §9.1).
        communication: limited communication for the splitting update; ``None`` means every
            robot hears every other at every step (the paper's assumption, docs/model.md §9.2).
    """

    name: str
    robots: tuple[Robot, ...]
    tasks: tuple[Task, ...]
    dt: float = 0.05
    horizon: float = 20.0
    deadline_margin: float = 0.5
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    connectivity: Connectivity | None = None
    sensing: Sensing = field(default_factory=Sensing)
    obstacles: tuple[Obstacle, ...] = ()
    targets: tuple[Target, ...] = ()
    failures: tuple[Failure, ...] = ()
    communication: Communication | None = None
    walls: tuple[Wall, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not 0 < len(self.name) <= MAX_NAME:
            raise ScenarioError(
                f"name must be a string of 1 to {MAX_NAME} characters, got {_show(self.name)}"
            )
        try:
            self.name.encode("utf-8")
        except UnicodeEncodeError:
            raise ScenarioError(f"name must be Unicode text, got {_show(self.name)}") from None
        _set(self, "dt", _number("dt", self.dt, "dt"))
        _set(self, "horizon", _number("horizon", self.horizon, "duration"))
        _set(self, "deadline_margin", _number("deadline_margin", self.deadline_margin, "time"))
        if self.horizon < self.dt:
            raise ScenarioError(f"horizon ({self.horizon}) must be >= dt ({self.dt})")
        if self.steps > MAX_STEPS:
            raise ScenarioError(
                f"horizon / dt must be at most {MAX_STEPS} steps, got {self.horizon:g} / "
                f"{self.dt:g} = {self.horizon / self.dt:.3g}"
            )
        for key, kind in (
            ("robots", Robot),
            ("tasks", Task),
            ("obstacles", Obstacle),
            ("targets", Target),
            ("failures", Failure),
            ("walls", Wall),
        ):
            items = tuple(getattr(self, key))
            if any(not isinstance(item, kind) for item in items):
                raise ScenarioError(f"{key} must hold {kind.__name__} objects")
            _set(self, key, items)
        if not self.robots:
            raise ScenarioError("robots must list at least one robot")
        if not self.tasks:
            raise ScenarioError("tasks must list at least one task")
        sections: tuple[tuple[str, type, bool], ...] = (
            ("controller", ControllerConfig, False),
            ("sensing", Sensing, False),
            ("connectivity", Connectivity, True),
            ("communication", Communication, True),
        )
        for key, section, optional in sections:
            value = getattr(self, key)
            if not isinstance(value, section) and not (optional and value is None):
                raise ScenarioError(f"{key} must be a {section.__name__} object")
        self._check_unicycles()
        self._check_splitting()
        self._check_failures()
        self._check_geometry()
        self._warn_unreachable()
        self._warn_fast_obstacles()

    @property
    def steps(self) -> int:
        """Number of integration steps in the horizon."""
        return max(1, round(self.horizon / self.dt))

    def _check_unicycles(self) -> None:
        """The look-ahead map's conditions (docs/dynamics.md): 2 l / dt > v_max, omega dt < pi;
        a double integrator's speed row (docs/model.md §9.8): a_max dt < v_max."""
        for i, r in enumerate(self.robots):
            if r.accel_limit * self.dt >= r.v_max:
                raise ScenarioError(
                    f"robots[{i}].a_max * dt must be < v_max = {r.v_max}, got "
                    f"{r.accel_limit} * {self.dt}"
                )
            if not r.is_unicycle:
                continue
            if r.omega_limit * self.dt >= math.pi:
                raise ScenarioError(
                    f"robots[{i}].omega_max * dt must be < pi, got {r.omega_limit} * {self.dt}"
                )
            if 2.0 * r.look <= r.v_max * self.dt:
                raise ScenarioError(
                    f"robots[{i}].lookahead must be > v_max * dt / 2 = "
                    f"{r.v_max * self.dt / 2:g}, got {r.look}"
                )
            for m, task in enumerate(self.tasks):
                if r.look >= task.radius:
                    raise ScenarioError(
                        f"robots[{i}].lookahead ({r.look}) must be < tasks[{m}].radius "
                        f"({task.radius}): the filter steers the look-ahead point into the task "
                        "disc shrunk by it"
                    )

    def _check_splitting(self) -> None:
        """Eq. 10 moves alpha by up to dt beta alpha h per step, h <= the latest deadline; rounding
        moves sum(alpha) from 1 by about 6e-17 times that product (measured), 6e-12 at
        :data:`MAX_SPLIT_STEP`."""
        latest = max(task.deadline for task in self.tasks)
        step = self.controller.beta * self.dt * latest
        if step > MAX_SPLIT_STEP:
            raise ScenarioError(
                f"controller.beta * dt * the latest deadline must be <= {_num(MAX_SPLIT_STEP)}, "
                f"got {self.controller.beta:g} * {self.dt:g} * {latest:g} = {step:.3g}"
            )

    def _check_failures(self) -> None:
        first: dict[int, int] = {}
        for f, failure in enumerate(self.failures):
            if failure.robot >= len(self.robots):
                raise ScenarioError(
                    f"failures[{f}].robot: unknown robot index {_show(failure.robot)}; the "
                    f"scenario has {len(self.robots)} robots (0-{len(self.robots) - 1})"
                )
            if failure.robot in first:
                raise ScenarioError(
                    f"failures[{f}].robot: robot {failure.robot} already fails in "
                    f"failures[{first[failure.robot]}]"
                )
            first[failure.robot] = f

    def _check_geometry(self) -> None:
        """Refuse overlapping starts, starts inside an obstacle and starts outside the
        connectivity region; the first offender in (robot, robots then obstacles) order is named."""
        robots = self.robots
        views = [("", [r.position for r in robots], [r.radius for r in robots])]
        if any(r.is_unicycle for r in robots):
            views.append(
                (
                    " (look-ahead discs: radius + lookahead about the look-ahead point)",
                    [r.control_point for r in robots],
                    [r.radius + r.look for r in robots],
                )
            )
        obstacles = [(o.center, o.radius) for o in self.obstacles]
        for where, centre, reach in views:
            found = _first_overlap(centre, reach, obstacles)
            on_wall = (
                (i, _WALL, w)
                for i in range(len(robots))
                for w, wall in enumerate(self.walls)
                if segment_distance(centre[i], wall.start, wall.end) < reach[i]
            )
            found = min((f for f in (found, next(on_wall, None)) if f is not None), default=None)
            if found is not None and found[1] == _ROBOT_PAIR:
                raise ScenarioError(
                    f"robots[{found[0]}] and robots[{found[2]}] overlap at the start{where}"
                )
            if found is not None and found[1] == _OBSTACLE:
                raise ScenarioError(
                    f"robots[{found[0]}] starts inside obstacles[{found[2]}]{where}"
                )
            if found is not None:
                raise ScenarioError(
                    f"robots[{found[0]}] overlaps walls[{found[2]}] at the start{where}"
                )
        conn = self.connectivity
        for i, a in enumerate(robots):
            if conn is not None and math.dist(a.position, conn.center) >= conn.radius:
                raise ScenarioError(f"robots[{i}] starts outside the connectivity region")

    def _warn_unreachable(self) -> None:
        for m, task in enumerate(self.tasks):
            best = min(
                (math.dist(r.position, task.center) - task.radius) / r.v_max for r in self.robots
            )
            if best > task.deadline:
                _warn(
                    f"tasks[{m}] cannot be reached before its deadline {task.deadline} s by any "
                    f"robot at full speed (fastest needs {best:.2f} s)",
                    UnreachableTaskWarning,
                )

    def escape_speed(self, i: int) -> float:
        """The speed at which robot i's filtered point can move in every direction.

        v_max for a single integrator; for a unicycle the radius of its input polygon's largest
        disc (docs/dynamics.md). An obstacle slower than this can always be outrun.
        """
        r = self.robots[i]
        if not r.is_unicycle:
            return r.v_max
        return float(point_speed(r.v_max, r.omega_limit, r.look, self.dt))

    def _warn_fast_obstacles(self) -> None:
        speeds = [self.escape_speed(i) for i in range(len(self.robots))]
        slowest = int(min(range(len(speeds)), key=speeds.__getitem__))
        for k, obs in enumerate(self.obstacles):
            if obs.speed > 0.0 and obs.speed >= speeds[slowest]:
                _warn(
                    f"obstacles[{k}] moves at {obs.speed:.3g}, not slower than robots[{slowest}] "
                    f"can move away ({speeds[slowest]:.3g}): the filter cannot guarantee "
                    "clearance from it",
                    FastObstacleWarning,
                )


_SECTIONS: dict[str, type] = {
    "controller": ControllerConfig,
    "connectivity": Connectivity,
    "sensing": Sensing,
    "communication": Communication,
}
_LISTS: dict[str, type] = {
    "robots": Robot,
    "tasks": Task,
    "obstacles": Obstacle,
    "targets": Target,
    "failures": Failure,
    "walls": Wall,
}
_TOP = ("name", "dt", "horizon", "deadline_margin")


def _build(kind: type, where: str, table: object) -> Any:
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where} must be a table, got {table!r}")
    names = {f.name for f in fields(kind)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ScenarioError(f"unknown key {unknown[0]!r} in {where}; allowed: {sorted(names)}")
    missing = [
        f.name
        for f in fields(kind)
        if f.name not in table and f.default is MISSING and f.default_factory is MISSING
    ]
    if missing:
        raise ScenarioError(f"{where}: missing required field {missing[0]!r}")
    try:
        return kind(**table)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}.{exc}") from None


def scenario_from_dict(data: Mapping[str, Any]) -> Scenario:
    """Build a scenario from the parsed TOML schema; unknown keys are errors."""
    allowed = set(_TOP) | set(_SECTIONS) | set(_LISTS)
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ScenarioError(f"unknown top-level key {unknown[0]!r}; allowed: {sorted(allowed)}")
    kwargs: dict[str, Any] = {k: data[k] for k in _TOP if k in data}
    for key, kind in _SECTIONS.items():
        if key in data:
            kwargs[key] = _build(kind, key, data[key])
    for key, kind in _LISTS.items():
        items = data.get(key, [])
        if not isinstance(items, list):
            raise ScenarioError(f"{key} must be an array of tables ([[{key}]])")
        kwargs[key] = tuple(_build(kind, f"{key}[{i}]", t) for i, t in enumerate(items))
    if "name" not in kwargs:
        raise ScenarioError("missing required key 'name'")
    return Scenario(**kwargs)


def builtin_toml(name: str) -> str:
    """Return the TOML text of a built-in scenario."""
    if name not in BUILTIN_SCENARIOS:
        raise ScenarioError(f"unknown built-in scenario {name!r}; built-ins: {BUILTIN_SCENARIOS}")
    return resources.files("splitcbf_env.scenarios").joinpath(f"{name}.toml").read_text("utf-8")


def _read(path: Path) -> str:
    """The text of a scenario file, or a one-line ScenarioError."""
    try:
        data = path.read_bytes() if path.is_file() else None
    except OSError as exc:
        raise ScenarioError(f"{_show(str(path))}: cannot read: {exc.strerror}") from None
    if data is None:
        raise ScenarioError(
            f"scenario {_show(str(path))} is neither a built-in {BUILTIN_SCENARIOS} nor a file"
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{_show(str(path))}: not a TOML text file (invalid UTF-8 at byte {exc.start})"
        ) from None


def load_scenario(source: str | Path | Scenario) -> Scenario:
    """Return a scenario from a :class:`Scenario`, a built-in name or a TOML file path."""
    if isinstance(source, Scenario):
        return source
    if isinstance(source, str) and source in BUILTIN_SCENARIOS:
        text = builtin_toml(source)
    else:
        text = _read(Path(source))
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {exc}") from None
    return scenario_from_dict(data)


_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped."""
    chars = (
        _ESCAPES.get(c, f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c) for c in text
    )
    return '"' + "".join(chars) + '"'


def _toml_value(value: object) -> str:
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _toml_table(obj: object) -> list[str]:
    return [
        f"{f.name} = {_toml_value(getattr(obj, f.name))}"
        for f in fields(obj)  # type: ignore[arg-type]
        if getattr(obj, f.name) is not None
    ]


def scenario_to_toml(scenario: Scenario) -> str:
    """Serialise a scenario to TOML that :func:`load_scenario` reads back to an equal object."""
    lines = [f"{k} = {_toml_value(getattr(scenario, k))}" for k in _TOP]
    for key in _SECTIONS:
        section = getattr(scenario, key)
        if section is not None:
            lines += ["", f"[{key}]", *_toml_table(section)]
    for key in _LISTS:
        for item in getattr(scenario, key):
            lines += ["", f"[[{key}]]", *_toml_table(item)]
    return "\n".join(lines) + "\n"
