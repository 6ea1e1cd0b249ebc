"""PettingZoo parallel environment: the task-deadline world with the split-CBF safety filter.

| property | value |
|---|---|
| API | PettingZoo Parallel (``parallel_env``); AEC via ``env()`` / ``raw_env()`` |
| agents | ``robot_0 ... robot_{N-1}``, all alive until the episode ends |
| action space | ``Box(-1, 1, (2,), float32)`` for every robot |
| observation space | ``Box(-1, 1, (D,), float32)``, D = 5 + 6 M + 3 K_team + 4 K_obs + 3 K_tgt |
| state | ``Box(-1, 1, (N * D,), float32)``: all observations concatenated |

**Actions.** ``action_mode="coverage"`` (default): the action is the coverage velocity of eq. 13,
``p3 a / (2 p1)`` with a = the proposed coverage gradient, in units of v_max; the reference is
``u_ref = v_max * action + deadline_pull`` (the p2 term of eq. 13) and eq. 19 filters it, so the
deadline stays enforced whatever the policy proposes. ``action_mode="velocity"``: the action is a
nominal velocity in units of v_max, and the filter returns the closest safe velocity. Actions
are float64-accepted; finite out-of-range actions are clipped to [-1, 1] and flagged
(``info["action_clipped"]``); NaN/inf, wrong shapes, unknown or missing agents raise ``ValueError``
naming the agent.

**Observations** (see :mod:`splitcbf_env.core.observations` for the field-by-field layout): own
position and velocity, time left, per task (relative position, h, own alpha, satisfied,
warning), the K nearest teammates, sensed obstacles and sensed undetected targets (padded, with
a present flag).

**Rewards**: :mod:`splitcbf_env.core.rewards` (team reward by default).

**Episode end**: terminated when every task is satisfied or missed and every target is
detected; truncated after ``max_cycles`` steps (default horizon / dt).

**Infos** (fresh objects every step, no wall-clock values): ``tasks_satisfied``,
``deadline_missed``, ``deadline_warning`` (M bools), ``alpha``, ``h`` (M floats, the robot's own
coefficient and eq. 6 value), ``u_nominal``, ``u_safe`` (2 floats, physical units),
``filter_status`` (``ok``/``relaxed``/``fallback``, ``off`` without the filter), ``slack`` (largest row slack), ``relaxed``
(names of relaxed rows), ``collision`` (bool), ``action_clipped`` (bool), ``coverage_grad``
(dH/dx over sensed targets, 2 floats), ``targets_detected`` (team total).
"""

from __future__ import annotations

import functools
import warnings
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from ..config import Scenario, load_scenario
from ..core.observations import ObservationConfig, observation_size, observe
from ..core.rewards import RewardConfig, rewards
from ..core.starts import random_start
from ..core.world import World, WorldState, early_warning, initial_state
from ..engine import Backend, step
from ..types import FloatArray
from .actions import ACTION_MODES, clip_actions, reference
from .infos import robot_infos
from .options import EnvOptions, check_max_cycles

__all__ = ["ACTION_MODES", "SplitCBFParallelEnv"]


class SplitCBFParallelEnv(ParallelEnv):
    """The split-CBF task-deadline world as a PettingZoo ``ParallelEnv`` (see module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        action_mode: ``"coverage"`` or ``"velocity"``.
        safety_filter: apply the CBF-QP filter (default); ``False`` is for ablations only and
            applies the reference clipped to the speed disc.
        backend: ``"exact"`` or ``"qpsolvers"``; solver: qpsolvers solver name.
        max_cycles: steps before truncation (default ``round(horizon / dt)``).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        randomize: radius (scenario length units) of a uniform perturbation of every robot's
            start, drawn from the env's seeded RNG at each reset; 0 keeps the scenario's starts.
        observation: neighbour slot counts; reward: reward weights.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "splitcbf_v0",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 20,
    }

    def __init__(
        self,
        scenario: str | Scenario = "paper_s1",
        action_mode: str = "coverage",
        safety_filter: bool = True,
        backend: Backend = "exact",
        solver: str = "osqp",
        max_cycles: int | None = None,
        render_mode: str | None = None,
        randomize: float = 0.0,
        observation: ObservationConfig | None = None,
        reward: RewardConfig | None = None,
    ) -> None:
        """Validate the options and build the spaces (see class docstring)."""
        self.scenario = load_scenario(scenario)
        self.options = EnvOptions(
            action_mode,
            safety_filter,
            backend,
            solver,
            randomize,
            observation or ObservationConfig(),
            reward or RewardConfig(),
        )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None,"
                f" got {render_mode!r}"
            )
        self.max_cycles = check_max_cycles(
            self.scenario.steps if max_cycles is None else max_cycles
        )
        self.render_mode = render_mode
        self.world = World.from_scenario(self.scenario)
        self.possible_agents = [f"robot_{i}" for i in range(self.world.n_robots)]
        self.agents: list[str] = []
        self._dim = observation_size(self.world, self.obs_config)
        self._np_random, _ = seeding.np_random(None)
        self._state: WorldState | None = None
        self._renderer: Any = None
        self._last: dict[str, Any] = {}

    @property
    def action_mode(self) -> str:
        """``"coverage"`` or ``"velocity"`` (from the options)."""
        return self.options.action_mode

    @property
    def obs_config(self) -> ObservationConfig:
        """Neighbour slot counts of the observations (from the options)."""
        return self.options.observation

    @functools.cache  # parallel_api_test checks the identity of returned spaces (B019 off)
    def observation_space(self, agent: str) -> spaces.Box:
        """``Box(-1, 1, (D,), float32)``, the same for every robot."""
        return spaces.Box(-1.0, 1.0, (self._dim,), np.float32)

    @functools.cache  # parallel_api_test checks the identity of returned spaces (B019 off)
    def action_space(self, agent: str) -> spaces.Box:
        """``Box(-1, 1, (2,), float32)``, the same for every robot."""
        return spaces.Box(-1.0, 1.0, (2,), np.float32)

    @property
    def world_state(self) -> WorldState:
        """The current batched (B = 1) world state; raises before ``reset``."""
        if self._state is None:
            raise RuntimeError("call reset() before using the environment")
        return self._state

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` reseeds the env's RNG (used by ``randomize``)."""
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        check_max_cycles(self.max_cycles)
        self.agents = list(self.possible_agents)
        start = random_start(self.world, self._np_random, self.options.randomize)
        self._state = initial_state(self.world, start[None])
        self._cycles = 0
        zero = np.zeros((1, self.world.n_robots, 2))
        h, _ = self.world.deadline_h(self._state.x, self._state.time(self.world.dt))
        warning = early_warning(self._state.pending, h)
        self._last = {"u": zero, "h": h, "warning": warning}
        obs = observe(self.world, self._state, zero, h, warning, self.obs_config)[0]
        infos = self._infos(zero, np.zeros(self.world.n_robots, bool))
        return {a: obs[i] for i, a in enumerate(self.agents)}, infos

    def _decode(self, actions: dict[str, Any]) -> tuple[FloatArray, np.ndarray]:
        """Validate the action dict; return actions ``(N, 2)`` float64 and a clipped flag."""
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict of agent -> action, got {type(actions).__name__}"
            )
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            raise ValueError(
                f"action given for unknown or finished agent {unknown[0]!r}; "
                f"live agents are {self.agents}"
            )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action given for live agent {missing[0]!r}")
        out = np.zeros((len(self.possible_agents), 2))
        for i, agent in enumerate(self.possible_agents):
            try:
                act = np.asarray(actions[agent], dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(
                    f"action of {agent!r} is not numeric: {actions[agent]!r}"
                ) from None
            if act.shape != (2,):
                raise ValueError(f"action of {agent!r} must have shape (2,), got {act.shape}")
            if not np.all(np.isfinite(act)):
                raise ValueError(f"action of {agent!r} contains NaN or inf: {act.tolist()}")
            out[i] = act
        clipped, flags = clip_actions(out[None])
        return clipped[0], flags[0]

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Filter, integrate, detect events, update coefficients (Algorithm 1), then report."""
        action, clipped = self._decode(actions)
        state = self.world_state
        u_ref = reference(self.world, state, action[None], self.action_mode)
        opt = self.options
        new_state, out = step(self.world, state, u_ref, opt.backend, opt.solver, opt.safety_filter)
        self._state = new_state
        self._cycles += 1
        self._last = {"u": out.u, "h": out.h, "warning": out.events.warning, "out": out}
        reward = rewards(self.world, new_state, out.u, out.events, opt.reward)[0]
        obs = observe(self.world, new_state, out.u, out.h, out.events.warning, self.obs_config)[0]
        done = bool(new_state.finished[0])
        trunc = self._cycles >= self.max_cycles
        infos = self._infos(u_ref, clipped)
        agents = self.agents
        result = (
            {a: obs[i] for i, a in enumerate(agents)},
            {a: float(reward[i]) for i, a in enumerate(agents)},
            dict.fromkeys(agents, done),
            dict.fromkeys(agents, trunc and not done),
            infos,
        )
        if done or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return result

    def _infos(self, u_ref: FloatArray, clipped: np.ndarray) -> dict[str, dict[str, Any]]:
        infos = robot_infos(
            self.world, self.world_state, self._last, u_ref, clipped[None], range(1)
        )
        return dict(zip(self.possible_agents, infos, strict=True))

    def state(self) -> np.ndarray:
        """Global state: every robot's observation concatenated ``(N * D,)`` float32."""
        st = self.world_state
        return observe(
            self.world, st, self._last["u"], self._last["h"], self._last["warning"], self.obs_config
        )[0].reshape(-1)

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an ``(H, W, 3)`` uint8 frame; ``human``: draw and return None."""
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None", UserWarning, stacklevel=2)
            return None
        from ..render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.scenario, window=self.render_mode == "human")
        st = self.world_state
        out = self._last.get("out")
        u_nom = None if out is None else out.u_ref[0]
        rgb = self._renderer.frame(
            float(st.time(self.world.dt)[0]),
            st.x[0],
            st.alpha[0],
            st.satisfied[0],
            st.detected[0],
            self._last["u"][0],
            u_nom,
        )
        return rgb if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickle everything but the renderer (rebuilt on demand), so copies continue exactly."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state
