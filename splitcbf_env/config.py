"""Scenario configuration: frozen, validated dataclasses, TOML loading and the built-ins.

A scenario is everything docs/model.md §1 calls the world (robots, tasks, obstacles, targets,
connectivity region, sensing) plus the controller constants of eq. 10 and eq. 13. Every class
validates itself at construction and raises :class:`ScenarioError` naming the offending field.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import tomllib

from .core.unicycle import point_speed

__all__ = [
    "BUILTIN_SCENARIOS",
    "Communication",
    "Connectivity",
    "ControllerConfig",
    "Failure",
    "FastObstacleWarning",
    "Obstacle",
    "Robot",
    "Scenario",
    "ScenarioError",
    "Sensing",
    "Target",
    "Task",
    "UnreachableTaskWarning",
    "builtin_toml",
    "load_scenario",
    "scenario_from_dict",
    "scenario_to_toml",
]

CLASS_K_NAMES = ("linear", "quadratic", "cubic")
PROTOCOLS = ("handover", "paper")
DYNAMICS = ("single_integrator", "unicycle")
BUILTIN_SCENARIOS = (
    "paper_s1",
    "paper_s2",
    "multi_task",
    "search",
    "crossing",
    "paper_s1_unicycle",
    "failure",
)


class ScenarioError(ValueError):
    """A scenario field is missing, malformed or physically impossible."""


class UnreachableTaskWarning(UserWarning):
    """No robot can reach a task before its deadline even at full speed from the start."""


class FastObstacleWarning(UserWarning):
    """An obstacle moves at least as fast as some robot can move away from it (docs/dynamics.md)."""


def _finite(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ScenarioError(f"{name} must be finite, got {value!r}")
    return float(value)


def _positive(name: str, value: object) -> float:
    out = _finite(name, value)
    if out <= 0.0:
        raise ScenarioError(f"{name} must be > 0, got {value!r}")
    return out


def _non_negative(name: str, value: object) -> float:
    out = _finite(name, value)
    if out < 0.0:
        raise ScenarioError(f"{name} must be >= 0, got {value!r}")
    return out


def _fraction(name: str, value: object, below: float) -> float:
    """``value`` in [0, below), or a ScenarioError naming ``name``."""
    out = _non_negative(name, value)
    if out >= below:
        raise ScenarioError(f"{name} must be < {below:g}, got {value!r}")
    return out


def _point(name: str, value: object) -> tuple[float, float]:
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
        raise ScenarioError(f"{name} must be a pair [x, y], got {value!r}")
    return (_finite(f"{name}[0]", value[0]), _finite(f"{name}[1]", value[1]))


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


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
    """

    position: tuple[float, float]
    radius: float = 15.0
    v_max: float = 15.0
    dynamics: str = "single_integrator"
    heading: float | None = None
    omega_max: float | None = None
    lookahead: float | None = None

    def __post_init__(self) -> None:
        _set(self, "position", _point("position", self.position))
        _set(self, "radius", _positive("radius", self.radius))
        _set(self, "v_max", _positive("v_max", self.v_max))
        if self.dynamics not in DYNAMICS:
            raise ScenarioError(f"dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        if not self.is_unicycle:
            for name in ("heading", "omega_max", "lookahead"):
                if getattr(self, name) is not None:
                    raise ScenarioError(
                        f'{name} is for unicycles only (dynamics = "unicycle"), got '
                        f"{getattr(self, name)!r} for a single integrator"
                    )
            return
        _set(self, "heading", _finite("heading", 0.0 if self.heading is None else self.heading))
        if self.omega_max is None:
            raise ScenarioError("omega_max is required for a unicycle")
        _set(self, "omega_max", _positive("omega_max", self.omega_max))
        look = 0.5 * self.radius if self.lookahead is None else self.lookahead
        _set(self, "lookahead", _positive("lookahead", look))

    @property
    def is_unicycle(self) -> bool:
        """Whether the robot has unicycle dynamics."""
        return self.dynamics == "unicycle"

    @property
    def look(self) -> float:
        """The look-ahead distance l (0 for a single integrator)."""
        return 0.0 if self.lookahead is None else self.lookahead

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
        _set(self, "radius", _positive("radius", self.radius))


@dataclass(frozen=True, slots=True)
class Task(_Disc):
    """Reach the open disc (center, radius) before ``deadline`` seconds (paper eq. 4-5)."""

    deadline: float

    def __post_init__(self) -> None:
        _Disc.__post_init__(self)
        _set(self, "deadline", _positive("deadline", self.deadline))


@dataclass(frozen=True, slots=True)
class Obstacle(_Disc):
    """A disc obstacle, known to a robot only within sensing range (paper III-C-2).

    ``center`` is its position at t = 0; it moves at the constant ``velocity`` (default still):
    o(t) = center + velocity t (docs/model.md §9).
    """

    velocity: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        _Disc.__post_init__(self)
        _set(self, "velocity", _point("velocity", self.velocity))

    @property
    def speed(self) -> float:
        """|velocity|."""
        return math.hypot(*self.velocity)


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
        _set(self, "range", _positive("range", self.range))
        _set(self, "detection_radius", _positive("detection_radius", self.detection_radius))
        if self.footprint is not None:
            _set(self, "footprint", _positive("footprint", self.footprint))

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
            raise ScenarioError(f"robot must be a robot index (int >= 0), got {self.robot!r}")
        _set(self, "at", _non_negative("at", self.at))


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
            _set(self, "range", _positive("range", self.range))
        _set(self, "dropout", _fraction("dropout", self.dropout, 1.0))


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
    """

    p1: float = 0.5
    p2: float = 3.0
    p3: float = 0.0
    beta: float = 0.05
    class_k: str = "linear"
    gain: float = 1.0
    protocol: str = "handover"
    floor_share: float = 0.05

    def __post_init__(self) -> None:
        _set(self, "p1", _positive("p1", self.p1))
        _set(self, "p2", _non_negative("p2", self.p2))
        _set(self, "p3", _non_negative("p3", self.p3))
        _set(self, "beta", _non_negative("beta", self.beta))
        _set(self, "gain", _positive("gain", self.gain))
        if self.class_k not in CLASS_K_NAMES:
            raise ScenarioError(f"class_k must be one of {CLASS_K_NAMES}, got {self.class_k!r}")
        if self.protocol not in PROTOCOLS:
            raise ScenarioError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        _set(self, "floor_share", _fraction("floor_share", self.floor_share, 0.5))


@dataclass(frozen=True, slots=True)
class Scenario:
    """A complete, validated scenario. Times in seconds, lengths and speeds in the paper's units.

    Attributes:
        name: identifier used for output folders.
        dt: integration step; horizon: episode length (both > 0, horizon >= dt).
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

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError(f"name must be a non-empty string, got {self.name!r}")
        _set(self, "dt", _positive("dt", self.dt))
        _set(self, "horizon", _positive("horizon", self.horizon))
        _set(self, "deadline_margin", _non_negative("deadline_margin", self.deadline_margin))
        if self.horizon < self.dt:
            raise ScenarioError(f"horizon ({self.horizon}) must be >= dt ({self.dt})")
        for key, kind in (
            ("robots", Robot),
            ("tasks", Task),
            ("obstacles", Obstacle),
            ("targets", Target),
            ("failures", Failure),
        ):
            items = tuple(getattr(self, key))
            if any(not isinstance(item, kind) for item in items):
                raise ScenarioError(f"{key} must hold {kind.__name__} objects")
            _set(self, key, items)
        if not self.robots:
            raise ScenarioError("robots must list at least one robot")
        if not self.tasks:
            raise ScenarioError("tasks must list at least one task")
        self._check_unicycles()
        if self.communication is not None and not isinstance(self.communication, Communication):
            raise ScenarioError("communication must be a Communication object")
        self._check_failures()
        self._check_geometry()
        self._warn_unreachable()
        self._warn_fast_obstacles()

    @property
    def steps(self) -> int:
        """Number of integration steps in the horizon."""
        return max(1, round(self.horizon / self.dt))

    def _check_unicycles(self) -> None:
        """The look-ahead map's conditions (docs/dynamics.md): 2 l / dt > v_max, omega dt < pi."""
        for i, r in enumerate(self.robots):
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

    def _check_failures(self) -> None:
        first: dict[int, int] = {}
        for f, failure in enumerate(self.failures):
            if failure.robot >= len(self.robots):
                raise ScenarioError(
                    f"failures[{f}].robot: unknown robot index {failure.robot}; the scenario has "
                    f"{len(self.robots)} robots (0-{len(self.robots) - 1})"
                )
            if failure.robot in first:
                raise ScenarioError(
                    f"failures[{f}].robot: robot {failure.robot} already fails in "
                    f"failures[{first[failure.robot]}]"
                )
            first[failure.robot] = f

    def _check_geometry(self) -> None:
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
        for where, centre, reach in views:
            for i in range(len(robots)):
                for j in range(i + 1, len(robots)):
                    if math.dist(centre[i], centre[j]) < reach[i] + reach[j]:
                        raise ScenarioError(
                            f"robots[{i}] and robots[{j}] overlap at the start{where}"
                        )
                for k, obs in enumerate(self.obstacles):
                    if math.dist(centre[i], obs.center) < reach[i] + obs.radius:
                        raise ScenarioError(f"robots[{i}] starts inside obstacles[{k}]{where}")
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
                warnings.warn(
                    f"tasks[{m}] cannot be reached before its deadline {task.deadline} s by any "
                    f"robot at full speed (fastest needs {best:.2f} s)",
                    UnreachableTaskWarning,
                    stacklevel=3,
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
                warnings.warn(
                    f"obstacles[{k}] moves at {obs.speed:.3g}, not slower than robots[{slowest}] "
                    f"can move away ({speeds[slowest]:.3g}): the filter cannot guarantee "
                    "clearance from it",
                    FastObstacleWarning,
                    stacklevel=3,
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


def load_scenario(source: str | Path | Scenario) -> Scenario:
    """Return a scenario from a :class:`Scenario`, a built-in name or a TOML file path."""
    if isinstance(source, Scenario):
        return source
    if isinstance(source, str) and source in BUILTIN_SCENARIOS:
        text = builtin_toml(source)
    else:
        path = Path(source)
        if not path.is_file():
            raise ScenarioError(
                f"scenario {str(source)!r} is neither a built-in {BUILTIN_SCENARIOS} nor a file"
            )
        text = path.read_text("utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: invalid TOML: {exc}") from None
    return scenario_from_dict(data)


def _toml_value(value: object) -> str:
    if isinstance(value, str):
        return f'"{value}"'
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
