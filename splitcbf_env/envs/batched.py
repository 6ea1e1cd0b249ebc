"""The batched environment: B copies of a scenario x N robots, the only place an env step is composed.

Every adapter (PettingZoo parallel and AEC with B = 1, the SB3 ``VecEnv``, RLlib) is a thin shell
over :class:`BatchedEnv`: it converts types and forwards, with no world logic of its own.

``reset(seed, mask)`` starts the copies selected by ``mask`` (all by default); with an int
``seed``, copy ``e`` draws its randomized start from ``np_random(seed + e)``, exactly as a
PettingZoo env reset with ``seed + e``. ``step(actions)`` takes actions ``(B, N, 2)`` in [-1, 1]
(finite values outside are clipped and flagged; NaN, inf, non-numbers or a wrong shape raise
:class:`~splitcbf_env.envs.inputs.EnvInputError`) and returns a frozen :class:`Transition` of
read-only arrays. A copy that ended keeps stepping until it is reset: adapters reset
the copies whose ``terminated | truncated`` is set.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from gymnasium.utils import seeding

from ..config import Scenario, load_scenario
from ..core.failures import draw_failure_times
from ..core.observations import ObservationConfig, ObservationLayout
from ..core.rewards import RewardConfig
from ..core.search import draw_targets
from ..core.starts import random_start
from ..core.world import World, WorldState, initial_state, pick_envs, select_envs
from ..fused.layout import Step
from ..safety.backend import FilterBackend
from ..types import BoolArray, FloatArray
from .actions import clip_actions
from .infos import fused_infos, reset_infos
from .inputs import EnvInputError, as_actions, check_mask, check_seed
from .options import EnvOptions, check_max_cycles

__all__ = ["BatchedEnv", "Transition"]


def _read_only(array: np.ndarray) -> np.ndarray:
    """A view of ``array`` that cannot be written through."""
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, slots=True, eq=False)
class Transition:
    """What a reset or a step returns, for the whole batch: read-only views, so writing into one
    raises instead of changing the env.

    Attributes:
        obs: observations ``(B, N, D)`` float32 (layout: :class:`ObservationLayout`).
        reward: rewards ``(B, N)``; zero after a reset.
        terminated: every task resolved and every target detected ``(B,)``.
        truncated: ``max_cycles`` reached without termination ``(B,)``.
        info: numeric infos, every value ``(B, N, ...)`` (:mod:`splitcbf_env.envs.infos`).
        state: the world state after the step.
        step: the compiled step's outputs, events included (:class:`~splitcbf_env.fused.layout.Step`,
            read-only views; ``None`` after a reset). The full filter result of a state (every
            robot's rows) is ``FusedStep.filter(state, u_ref, full=True)``.
    """

    obs: np.ndarray
    reward: FloatArray
    terminated: BoolArray
    truncated: BoolArray
    info: dict[str, np.ndarray]
    state: WorldState
    _step: Step | None = None

    @property
    def step(self) -> Step | None:
        """The compiled step's outputs (see the class docstring), made read-only when read."""
        if self._step is None:
            return None
        return Step(*(_read_only(a) for a in self._step))

    def __post_init__(self) -> None:
        """Replace every array (state and infos included) by a read-only view."""
        for name in ("obs", "reward", "terminated", "truncated"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        object.__setattr__(self, "info", {k: _read_only(v) for k, v in self.info.items()})
        st = self.state
        frozen = {f.name: _read_only(getattr(st, f.name)) for f in fields(st)}
        object.__setattr__(self, "state", WorldState(**frozen))

    @property
    def done(self) -> BoolArray:
        """``terminated | truncated`` ``(B,)``."""
        return self.terminated | self.truncated


class BatchedEnv:
    """``num_envs`` copies of a scenario, stepped as one batch (see the module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        num_envs: number of copies B.
        action_mode: ``"coverage"`` (the action is eq. 13's coverage term; the env adds the
            deadline term) or ``"velocity"`` (the action is a nominal velocity), in units of v_max.
        backend: filter backend or its name; ``"off"`` applies the reference clipped to the speed
            disc (ablations only).
        max_cycles: steps before truncation (default ``round(horizon / dt)``).
        randomize: radius of a seeded uniform perturbation of every start; 0 keeps the starts.
        failure_rate: random robot failures per robot per second, drawn at every reset from the
            copy's seeded generator and combined with the scenario's ``[[failures]]``
            (docs/model.md §9.1); 0 draws none.
        observation: neighbour slot counts and the coverage memory; reward: reward weights.
        randomize_targets: draw every copy's targets uniformly over the map (outside obstacles
            and task discs) at each reset, from the copy's seeded generator after its other
            draws (docs/model.md §9.5).
    """

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper_s1",
        num_envs: int = 1,
        *,
        action_mode: str = "coverage",
        backend: FilterBackend | str = "exact",
        max_cycles: int | None = None,
        randomize: float = 0.0,
        failure_rate: float = 0.0,
        observation: ObservationConfig | None = None,
        reward: RewardConfig | None = None,
        randomize_targets: bool = False,
    ) -> None:
        """Validate everything once (errors name the option)."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.scenario = load_scenario(scenario)
        self.options = EnvOptions(
            action_mode,
            FilterBackend.coerce(backend),
            randomize,
            failure_rate,
            observation or ObservationConfig(),
            reward or RewardConfig(),
            randomize_targets,
        )
        self.world = World.from_scenario(self.scenario)
        self.num_envs, self.n_robots = num_envs, self.world.n_robots
        self.action_mode = self.options.action_mode
        self.layout = ObservationLayout.of(self.world, self.options.observation)
        self.max_cycles = self.scenario.steps if max_cycles is None else max_cycles
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._state: WorldState | None = None  # the env's own (writable) arrays
        self._last: Transition | None = None
        self._u: FloatArray = np.zeros((num_envs, self.n_robots, 2))
        self._cycles: np.ndarray = np.zeros(num_envs, dtype=np.int64)
        self._info: dict[str, np.ndarray] = {}
        from ..fused.step import FusedStep  # compiles (or loads from the cache) on first use

        self._fused = FusedStep(
            self.world,
            backend=self.options.backend,
            velocity_mode=self.action_mode == "velocity",
            observation=self.options.observation,
            reward=self.options.reward,
        )

    @property
    def max_cycles(self) -> int:
        """Steps before truncation (validated when set)."""
        return self._max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._max_cycles = check_max_cycles(value)

    @property
    def obs_dim(self) -> int:
        """D, the length of one robot's observation."""
        return self.layout.size

    @property
    def last(self) -> Transition | None:
        """The latest reset's or step's :class:`Transition` (None before ``reset``)."""
        return self._last

    @property
    def state(self) -> WorldState:
        """The current world state (read-only arrays, as in :attr:`last`); raises before reset."""
        if self._last is None:
            raise RuntimeError("call reset() before using the environment")
        return self._last.state

    def reset(self, seed: int | None = None, mask: BoolArray | None = None) -> Transition:
        """Start the copies in ``mask`` (a bool array ``(B,)``, all if None); an int ``seed`` >= 0
        seeds copy e with seed + e."""
        b, n = self.num_envs, self.n_robots
        seed = check_seed(seed)
        mask = check_mask(mask, b)
        copies = np.flatnonzero(mask)
        if seed is not None:
            for e in copies:
                self._rngs[e] = seeding.np_random(seed + int(e))[0]
        x = np.broadcast_to(self.world.x0, (b, n, 2)).copy()
        fail_at = np.broadcast_to(self.world.fail_at, (b, n)).copy()
        link_seed = np.zeros(b, dtype=np.int64)
        targets = np.broadcast_to(self.world.targets, (b, *self.world.targets.shape)).copy()
        horizon, rate = self.scenario.horizon, self.options.failure_rate
        for e in copies:
            rng = self._rngs[e]
            x[e] = random_start(self.world, rng, self.options.randomize)
            fail_at[e] = np.minimum(fail_at[e], draw_failure_times(rng, n, rate, horizon))
            if self.scenario.communication is not None:
                link_seed[e] = rng.integers(2**62)
            if self.options.randomize_targets:
                targets[e] = draw_targets(self.world, rng)
        fresh = initial_state(
            self.world,
            x,
            fail_at=fail_at,
            link_seed=link_seed,
            targets=targets,
        )
        fresh = self._fused.start(fresh)
        if self._state is not None:  # the copies outside mask go on as they were
            fresh = select_envs(mask, fresh, self._state)
        self._state = fresh
        self._u = pick_envs(mask, np.zeros((b, n, 2)), self._u)
        self._cycles = pick_envs(mask, np.zeros(b, dtype=np.int64), self._cycles)
        start = self._fused.observe(fresh, self._u)
        infos = reset_infos(fresh, np.array(start.coverage_grad))
        if self._info:
            infos = {k: pick_envs(mask, v, self._info[k]) for k, v in infos.items()}
        self._info = infos
        none = np.zeros(b, dtype=bool)
        self._last = Transition(start.obs, np.zeros((b, n)), none, none, infos, fresh)
        return self._last

    def _decode(self, actions: object) -> tuple[FloatArray, BoolArray]:
        """Validate actions ``(B, N, 2)``: clipped actions and which were clipped ``(B, N)``."""
        act = as_actions(actions, (self.num_envs, self.n_robots, 2), "actions")
        bad = ~np.all(np.isfinite(act), axis=-1)
        if np.any(bad):
            e, i = np.argwhere(bad)[0]
            raise EnvInputError(f"action of robot_{i} in copy {e} contains NaN or inf: {act[e, i]}")
        return clip_actions(act)

    def step(self, actions: object) -> Transition:
        """Reference -> filter -> integrate -> events -> coefficients -> rewards -> observe."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        state = self._state
        action, clipped = self._decode(actions)
        new_state, out = self._fused(state, action)
        self._state, self._u = new_state, out.u
        self._info = fused_infos(new_state, out, clipped)
        self._cycles = self._cycles + 1
        terminated = new_state.finished
        truncated = (self._cycles >= self.max_cycles) & ~terminated
        self._last = Transition(
            out.obs, out.reward, terminated, truncated, self._info, new_state, out
        )
        return self._last
