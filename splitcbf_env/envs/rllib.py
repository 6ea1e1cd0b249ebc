"""An RLlib ``MultiAgentEnv`` over the batched core: E copies x N robots, one shared module.

A thin adapter over :class:`~splitcbf_env.envs.batched.BatchedEnv` with B = E copies: agent
``copy{e}_robot{i}`` is robot ``i`` of copy ``e``; every agent has the same spaces, so one RLlib
module serves them all (parameter sharing).

**Why one env of E copies.** RLlib 2.61's ``MultiAgentEnvRunner`` vectorizes a ``MultiAgentEnv``
only by building ``num_envs_per_env_runner`` separate Python envs and stepping them one by one
(``SyncVectorMultiAgentEnv``). To serve a runner's E copies with one batched step, the runner
keeps ``num_envs_per_env_runner = 1`` and this env holds the E copies itself.

**Episode ends.** RLlib forbids an agent id to come back within an episode, so a copy that ends
does not restart on its own: its agents report their final observation with ``terminated``
(every task resolved and every target detected) or ``truncated`` (``max_cycles``) once and are
absent afterwards, while the other copies go on. The RLlib episode ends (``__all__``) when the
last copy ends, and the next ``reset`` starts all E copies. The cost: a copy that ends early
idles (it is still stepped in the batch, but produces no samples) until the slowest copy ends;
with a fixed horizon and no early termination (``search``) every copy ends at the same step and
nothing idles.

**Global state.** ``global_state=True`` (for a centralised critic, ``--algo mappo``) makes every
agent's observation a dict: ``"obs"``, its own observation, and ``"state"``, its copy's global
state (:meth:`SplitCBFMultiAgentEnv.state`: the PettingZoo env's ``state()``, every robot's
observation concatenated in robot order, in ``state_space``).

Infos are empty dicts for speed (RLlib stores every info); ``full_infos=True`` gives the
PettingZoo env's per-robot info dicts. ``last`` holds the latest
:class:`~splitcbf_env.envs.batched.Transition`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from ray.rllib.env.multi_agent_env import MultiAgentEnv
from ray.rllib.utils.typing import AgentID, MultiAgentDict

from ..types import BoolArray
from .batched import BatchedEnv, Transition
from .infos import robot_dicts
from .inputs import EnvInputError, as_actions, check_options

__all__ = ["SplitCBFMultiAgentEnv", "agent_id"]


def agent_id(copy: int, robot: int) -> str:
    """The RLlib agent id of robot ``robot`` of copy ``copy``."""
    return f"copy{copy}_robot{robot}"


class SplitCBFMultiAgentEnv(MultiAgentEnv):
    """E batched copies of a scenario as one RLlib ``MultiAgentEnv`` (see module docstring).

    Args:
        config: RLlib's ``env_config``: ``scenario`` (name, TOML path or Scenario), ``num_envs``
            (copies E, default 1), ``full_infos`` (default False), ``global_state`` (default
            False: see the module docstring) and any
            :class:`~splitcbf_env.envs.batched.BatchedEnv` keyword (action_mode, backend,
            max_cycles, randomize, failure_rate, observation, reward,
            randomize_targets).
    """

    def __init__(self, config: Mapping[str, Any] | None = None) -> None:
        """Build the batch and the (identical) spaces of every agent."""
        super().__init__()
        options = dict(config or {})
        scenario = options.pop("scenario", "paper_s1")
        copies = options.pop("num_envs", 1)
        self.full_infos = bool(options.pop("full_infos", False))
        self.global_state = bool(options.pop("global_state", False))
        self.core = BatchedEnv(scenario, copies, **options)
        self.copies, self.n = copies, self.core.n_robots
        self._ids = np.array(
            [[agent_id(e, i) for i in range(self.n)] for e in range(copies)], dtype=object
        )
        self.possible_agents: list[AgentID] = list(self._ids.reshape(-1))
        self.agents: list[AgentID] = []
        obs_space: spaces.Space[Any] = spaces.Box(-1.0, 1.0, (self.core.obs_dim,), np.float32)
        self.state_space = spaces.Box(-1.0, 1.0, (self.n * self.core.obs_dim,), np.float32)
        if self.global_state:
            obs_space = spaces.Dict({"obs": obs_space, "state": self.state_space})
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_spaces = dict.fromkeys(self.possible_agents, obs_space)
        self.action_spaces = dict.fromkeys(self.possible_agents, act_space)
        self._live = np.zeros((copies, self.n), dtype=bool)
        self._terminated = np.zeros(copies, dtype=bool)
        self.last: Transition | None = None

    def reset(  # type: ignore[override]  # RLlib's multi-agent reset, not gymnasium's
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[MultiAgentDict, MultiAgentDict]:
        """Start all E copies; an int ``seed`` >= 0 seeds copy e with seed + e."""
        check_options(options)
        tr = self.core.reset(seed=seed)
        self.last = tr
        self._live[:] = True
        self._terminated[:] = False
        self.agents = list(self.possible_agents)
        return self._observations(tr, self._live), self._infos(tr, self._live)

    def state(self) -> np.ndarray:
        """The global state of every copy ``(E, N * D)`` float32: the PettingZoo env's
        ``state()`` (every robot's observation concatenated), a fresh array."""
        if self.last is None:
            raise RuntimeError("call reset() before using the environment")
        return self.last.obs.reshape(self.copies, -1).copy()

    def _observations(self, tr: Transition, mask: BoolArray) -> MultiAgentDict:
        """The observations of the agents in ``mask``, with their copy's state if asked."""
        if not self.global_state:
            return self._select(tr.obs, mask)
        states = self.state()[np.nonzero(mask)[0]]
        return {
            aid: {"obs": obs, "state": state}
            for aid, obs, state in zip(self._ids[mask], tr.obs[mask], states, strict=True)
        }

    def _select(self, values: np.ndarray, mask: BoolArray) -> MultiAgentDict:
        """``values`` ``(E, N, ...)`` as a dict over the agents in ``mask`` ``(E, N)``."""
        return dict(zip(self._ids[mask], values[mask], strict=True))

    def _infos(self, tr: Transition, mask: BoolArray) -> MultiAgentDict:
        if not self.full_infos:
            return {aid: {} for aid in self._ids[mask].tolist()}
        dicts = np.array(robot_dicts(tr.info), dtype=object).reshape(self.copies, self.n)
        return dict(zip(self._ids[mask], dicts[mask], strict=True))

    def _actions(self, action_dict: MultiAgentDict) -> np.ndarray:
        """The actions ``(E, N, 2)``; agents that left act zero (their actions are ignored)."""
        if not self._live.any():
            raise RuntimeError("the episode is over: call reset() before step()")
        unknown = sorted(map(str, set(action_dict) - set(self.possible_agents)))
        if unknown:
            raise EnvInputError(f"action given for unknown agent {unknown[0]!r}")
        out = np.zeros((self.copies, self.n, 2))
        for e, i in np.argwhere(self._live):
            aid = self._ids[e, i]
            if aid not in action_dict:
                raise EnvInputError(f"no action given for live agent {aid!r}")
            out[e, i] = as_actions(action_dict[aid], (2,), f"action of {aid!r}")
        return out

    def _leaving(self, tr: Transition) -> tuple[BoolArray, BoolArray]:
        """Which live agents leave now, terminated or truncated ``(E, N)`` each.

        Every agent of a copy leaves with its copy; a robot that fails leaves on its own,
        terminated (docs/model.md §9.1).
        """
        terminated = np.repeat(tr.terminated[:, None], self.n, axis=1) | tr.state.failed
        truncated = np.repeat(tr.truncated[:, None], self.n, axis=1) & ~terminated
        return self._live & terminated, self._live & truncated

    def step(  # type: ignore[override]  # RLlib's multi-agent step, not gymnasium's
        self, action_dict: MultiAgentDict
    ) -> tuple[MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict, MultiAgentDict]:
        """Step all copies; the agents that acted get their observation, reward and flags."""
        tr = self.core.step(self._actions(action_dict))
        self.last = tr
        acted = self._live.copy()
        terminated, truncated = self._leaving(tr)
        ending = np.any(acted, axis=1) & tr.done
        self._terminated = np.where(ending, tr.terminated, self._terminated)
        self._live &= ~(terminated | truncated)
        self.agents = self._ids[self._live].tolist()
        done = not self._live.any()
        terms = {a: bool(v) for a, v in self._select(terminated, acted).items()}
        truncs = {a: bool(v) for a, v in self._select(truncated, acted).items()}
        terms["__all__"] = done and bool(np.all(self._terminated))
        truncs["__all__"] = done and not terms["__all__"]
        rewards = {a: float(r) for a, r in self._select(tr.reward, acted).items()}
        return self._observations(tr, acted), rewards, terms, truncs, self._infos(tr, acted)
