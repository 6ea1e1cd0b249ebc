"""PettingZoo parallel environment: the task-deadline world with the split-CBF safety filter.

| property | value |
|---|---|
| API | PettingZoo Parallel (``parallel_env``); AEC via ``env()`` / ``raw_env()`` |
| agents | ``robot_0 ... robot_{N-1}``; a robot that fails terminates once, then leaves ``agents`` |
| action space | ``Box(-1, 1, (2,), float32)`` for every robot |
| observation space | ``Box(-1, 1, (D,), float32)``, D = 5 + 6 M + 3 K_team + 4 K_obs + 3 K_tgt |
| state | ``state_space = Box(-1, 1, (N * D,), float32)``: all observations concatenated |

**Actions.** ``action_mode="coverage"`` (default): the action is the coverage velocity of eq. 13,
``p3 a / (2 p1)`` with a = the proposed coverage gradient, in units of v_max; the reference is
``u_ref = v_max * action + deadline_pull`` (the p2 term of eq. 13) and eq. 19 filters it, so the
deadline stays enforced whatever the policy proposes. ``action_mode="velocity"``: the action is a
nominal velocity in units of v_max, and the filter returns the closest safe velocity. Actions
are float64-accepted; finite out-of-range actions are clipped to [-1, 1] and flagged
(``info["action_clipped"]``); NaN/inf, non-real numbers (strings, complex, bools), wrong shapes,
unknown or missing live agents raise :class:`~splitcbf_env.envs.inputs.EnvInputError` (a
``ValueError``) naming the agent. Actions for agents that already left (a failed robot) are ignored,
since TorchRL and BenchMARL send one for every agent of a group.

**Observations** (see :mod:`splitcbf_env.core.observations` for the field-by-field layout): own
position and velocity, time left, per task (relative position, h, own alpha, satisfied,
warning), the K nearest teammates, sensed obstacles and sensed undetected targets (padded, with
a present flag).

**Rewards**: :mod:`splitcbf_env.core.rewards` (team reward by default).

**Episode end**: terminated when every task is satisfied or missed and every target is
detected; truncated after ``max_cycles`` steps (default horizon / dt).

**Returns** are fresh arrays: writing into an observation, an info or ``state()`` never changes
the env. ``reset(seed=...)`` takes an int >= 0 or None, ``options`` a dict or None.

**Infos** (fresh objects every step, no wall-clock values, numbers only: bools, ints, floats
and fixed-shape arrays, the same keys from ``reset`` on): see :mod:`splitcbf_env.envs.infos`.
``filter_status`` is a :class:`~splitcbf_env.safety.problem.FilterStatus` code and ``relaxed``
a bool per :class:`~splitcbf_env.safety.problem.RowKind`.

This env is a thin adapter over :class:`~splitcbf_env.envs.batched.BatchedEnv` with one copy.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import parallel_to_aec, wrappers
from pettingzoo.utils.env import AECEnv

from ..config import Scenario
from ..core.observations import ObservationConfig
from ..core.rewards import RewardConfig
from ..core.world import World, WorldState
from ..safety.backend import FilterBackend
from .actions import ACTION_MODES
from .batched import BatchedEnv, Transition
from .infos import robot_dicts
from .inputs import EnvInputError, as_actions, check_options

__all__ = ["ACTION_MODES", "SplitCBFParallelEnv", "env", "parallel_env", "raw_env"]


class SplitCBFParallelEnv(ParallelEnv):
    """The split-CBF task-deadline world as a PettingZoo ``ParallelEnv`` (see module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        action_mode: ``"coverage"`` or ``"velocity"``.
        backend: a :class:`~splitcbf_env.safety.backend.FilterBackend` or its name: ``"exact"``
            (default), ``"qpsolvers"`` (OSQP), or ``"off"`` for ablations only (the reference
            clipped to the speed disc).
        max_cycles: steps before truncation (default ``round(horizon / dt)``).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        randomize: radius (scenario length units) of a uniform perturbation of every robot's
            start, drawn from the env's seeded RNG at each reset; 0 keeps the scenario's starts.
        failure_rate: random robot failures per robot per second, drawn from the env's seeded
            RNG at each reset (with the scenario's ``[[failures]]``); a failed robot's agent
            terminates once and leaves ``agents``.
        observation: neighbour slot counts and the coverage memory; reward: reward weights.
        randomize_targets: draw the targets at each reset from the env's seeded RNG
            (docs/model.md §9.5).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "splitcbf_v0",
        "render_modes": ["rgb_array", "human"],
        "is_parallelizable": True,
        "render_fps": 20,
    }

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper_s1",
        action_mode: str = "coverage",
        backend: FilterBackend | str = "exact",
        max_cycles: int | None = None,
        render_mode: str | None = None,
        randomize: float = 0.0,
        failure_rate: float = 0.0,
        observation: ObservationConfig | None = None,
        reward: RewardConfig | None = None,
        randomize_targets: bool = False,
    ) -> None:
        """Validate the options and build the spaces (see class docstring)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None,"
                f" got {render_mode!r}"
            )
        self.core = BatchedEnv(
            scenario,
            1,
            action_mode=action_mode,
            backend=backend,
            max_cycles=max_cycles,
            randomize=randomize,
            failure_rate=failure_rate,
            observation=observation,
            reward=reward,
            randomize_targets=randomize_targets,
        )
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(self.core.n_robots)]
        dim = self.core.obs_dim
        self.observation_spaces = {
            a: spaces.Box(-1.0, 1.0, (dim,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-1.0, 1.0, (len(self.possible_agents) * dim,), np.float32)
        self.agents: list[str] = []
        self._last: Transition | None = None
        self._renderer: Any = None

    @property
    def world(self) -> World:
        """The scenario as arrays (``self.core`` is the batched env with everything else)."""
        return self.core.world

    @property
    def max_cycles(self) -> int:
        """Steps before truncation (PettingZoo's checkers set it)."""
        return self.core.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.core.max_cycles = value

    @property
    def world_state(self) -> WorldState:
        """The current batched (B = 1) world state; raises before ``reset``."""
        return self.core.state

    def _space(self, table: dict[str, spaces.Box], agent: str) -> spaces.Box:
        try:
            return table[agent]
        except (KeyError, TypeError):
            raise EnvInputError(
                f"unknown agent {agent!r}; agents are {self.possible_agents}"
            ) from None

    def observation_space(self, agent: str) -> spaces.Box:
        """``Box(-1, 1, (D,), float32)``, the same object for an agent every call."""
        return self._space(self.observation_spaces, agent)

    def action_space(self, agent: str) -> spaces.Box:
        """``Box(-1, 1, (2,), float32)``, the same object for an agent every call."""
        return self._space(self.action_spaces, agent)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` reseeds the env's RNG (``randomize``, ``failure_rate``)."""
        check_options(options)
        self._last = self.core.reset(seed=seed)
        failed = self._last.state.failed[0]
        self.agents = [a for i, a in enumerate(self.possible_agents) if not failed[i]]
        return self._obs(self._last), self._infos(self._last)

    def _obs(self, tr: Transition) -> dict[str, np.ndarray]:
        obs = tr.obs[0]
        return {a: obs[i].copy() for i, a in enumerate(self.possible_agents) if a in self.agents}

    def _infos(self, tr: Transition) -> dict[str, dict[str, Any]]:
        dicts = robot_dicts(tr.info)
        return {a: dicts[i] for i, a in enumerate(self.possible_agents) if a in self.agents}

    def _actions(self, actions: dict[str, Any]) -> np.ndarray:
        """The action dict as ``(1, N, 2)``; errors name the agent."""
        if self._last is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if not isinstance(actions, dict):
            raise TypeError(
                f"actions must be a dict of agent -> action, got {type(actions).__name__}"
            )
        unknown = sorted(map(str, set(actions) - set(self.possible_agents)))
        if unknown:
            raise EnvInputError(
                f"action given for unknown agent {unknown[0]!r}; agents are {self.possible_agents}"
            )
        out = np.zeros((1, len(self.possible_agents), 2))
        for i, agent in enumerate(self.possible_agents):
            if agent not in self.agents:
                continue  # a finished agent (e.g. a failed robot): its action is ignored
            if agent not in actions:
                raise EnvInputError(f"no action given for live agent {agent!r}")
            act = as_actions(actions[agent], (2,), f"action of {agent!r}")
            if not np.all(np.isfinite(act)):
                raise EnvInputError(f"action of {agent!r} contains NaN or inf: {act.tolist()}")
            out[0, i] = act
        return out

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Forward the actions to the batched env and convert its transition to dicts."""
        tr = self.core.step(self._actions(actions))
        self._last = tr
        term, trunc = bool(tr.terminated[0]), bool(tr.truncated[0])
        agents = self.agents
        failed = tr.state.failed[0]
        index = {a: i for i, a in enumerate(self.possible_agents)}
        result = (
            self._obs(tr),
            {a: float(tr.reward[0, index[a]]) for a in agents},
            {a: term or bool(failed[index[a]]) for a in agents},
            dict.fromkeys(agents, trunc),
            self._infos(tr),
        )
        self.agents = [] if term or trunc else [a for a in agents if not failed[index[a]]]
        if self.render_mode == "human":
            self.render()
        return result

    def state(self) -> np.ndarray:
        """Global state: every robot's observation concatenated ``(N * D,)`` float32, a fresh
        array in ``state_space``."""
        if self._last is None:
            raise RuntimeError("call reset() before using the environment")
        return self._last.obs[0].reshape(-1).copy()

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an ``(H, W, 3)`` uint8 frame; ``human``: draw in a window, return None.

        As in Gymnasium and PettingZoo, there is nothing to draw before :meth:`reset`: calling
        it first raises ``RuntimeError``. ``render_mode=None`` warns and returns None; ``human``
        without a display (a non-interactive matplotlib backend) warns once and shows nothing.
        """
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None", UserWarning, stacklevel=2)
            return None
        from ..render import Renderer
        from .frames import copy_frame

        if self._renderer is None:
            self._renderer = Renderer(self.core.scenario, window=self.render_mode == "human")
        rgb = copy_frame(self._renderer, self.core, 0)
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


parallel_env = SplitCBFParallelEnv
"""The PettingZoo parallel env (the class itself, so ``help(parallel_env)`` shows every option)."""


def raw_env(*args: Any, **kwargs: Any) -> AECEnv:
    """The AEC env converted by ``parallel_to_aec``, unwrapped; arguments as ``parallel_env``."""
    return parallel_to_aec(SplitCBFParallelEnv(*args, **kwargs))


def env(*args: Any, **kwargs: Any) -> AECEnv:
    """The AEC env with PettingZoo's order-enforcing wrapper; arguments as ``parallel_env``."""
    return wrappers.OrderEnforcingWrapper(raw_env(*args, **kwargs))
