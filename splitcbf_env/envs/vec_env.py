"""A stable-baselines3 ``VecEnv`` over the batched core: every robot of every copy is a sub-env.

``num_envs`` copies of the scenario run as one batch (B = num_envs) through the same core
functions as the PettingZoo env, so sub-environment ``e * N + i`` is robot ``i`` of copy ``e``
with parameter sharing, as SuperSuit's conversion gives, but with no Python loop over envs or
robots in ``step`` (only the per-copy seeded draws of ``randomize`` at episode resets, and the
list of info dicts SB3 requires, loop).

Seeding follows SB3: ``seed(s)`` applies at the next ``reset``, copy ``e`` drawing from
``np_random(s + e)``, exactly as ``SplitCBFParallelEnv.reset(seed=s + e)`` would, so with the same
actions observations, rewards and (with ``full_infos=True``) infos equal the PettingZoo env's.
Copies auto-reset when they terminate or reach ``max_cycles``; SB3's ``terminal_observation`` and
``TimeLimit.truncated`` are set then. ``last_state`` and ``last_output`` hold the batch's state and
:class:`~splitcbf_env.engine.StepOutput` of the latest step, before any auto-reset.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ..config import Scenario, load_scenario
from ..core.observations import observation_size, observe
from ..core.rewards import rewards
from ..core.starts import random_start
from ..core.world import World, WorldState, early_warning, initial_state, select_envs
from ..engine import step
from .actions import clip_actions, reference
from .infos import robot_infos
from .options import EnvOptions, check_max_cycles

__all__ = ["SplitCBFVecEnv", "make_vec_env"]


class SplitCBFVecEnv(VecEnv):
    """``num_envs`` batched copies of a scenario as an SB3 ``VecEnv`` of ``num_envs * N`` robots.

    Args:
        scenario: built-in name, TOML path or Scenario.
        num_envs: number of copies B.
        max_cycles: steps per episode (default horizon / dt).
        full_infos: build the PettingZoo env's per-robot info dicts every step (slower);
            otherwise infos are empty except for SB3's keys at episode ends.
        options: :class:`EnvOptions` fields (action_mode, safety_filter, backend, solver,
            randomize, observation, reward).
    """

    def __init__(
        self,
        scenario: str | Scenario = "paper_s1",
        num_envs: int = 1,
        max_cycles: int | None = None,
        full_infos: bool = False,
        **options: Any,
    ) -> None:
        """Validate and build the batch (see class docstring)."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.scenario = load_scenario(scenario)
        self.options = EnvOptions(**options)
        self.world = World.from_scenario(self.scenario)
        self.copies = num_envs
        self.n = self.world.n_robots
        self.max_cycles = check_max_cycles(
            self.scenario.steps if max_cycles is None else max_cycles
        )
        self.full_infos = full_infos
        self.render_mode = None
        dim = observation_size(self.world, self.options.observation)
        super().__init__(
            num_envs * self.n,
            spaces.Box(-1.0, 1.0, (dim,), np.float32),
            spaces.Box(-1.0, 1.0, (2,), np.float32),
        )
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self._pending_seed: int | None = None
        self._state: WorldState | None = None
        self._actions: np.ndarray | None = None

    def _starts(self, envs: Iterable[int], x: np.ndarray) -> np.ndarray:
        for e in envs:
            x[e] = random_start(self.world, self._rngs[e], self.options.randomize)
        return x

    def _observe(self, state: WorldState, last: dict[str, Any]) -> np.ndarray:
        obs = observe(
            self.world, state, last["u"], last["h"], last["warning"], self.options.observation
        )
        return obs.reshape(self.num_envs, -1)

    def _fresh(self, envs: np.ndarray, state: WorldState | None) -> tuple[WorldState, dict]:
        """States and last-step data with the copies in ``envs`` (bool ``(B,)``) reset."""
        x = self._starts(
            np.flatnonzero(envs), np.broadcast_to(self.world.x0, (self.copies, self.n, 2)).copy()
        )
        new = initial_state(self.world, x)
        merged = new if state is None else select_envs(envs, new, state)
        h, _ = self.world.deadline_h(merged.x, merged.time(self.world.dt))
        warning = early_warning(merged.pending, h)
        return merged, {"u": np.zeros((self.copies, self.n, 2)), "h": h, "warning": warning}

    def reset(self) -> np.ndarray:
        """Reset every copy (applying a pending seed once) and return the observations."""
        if self._pending_seed is not None:
            self._rngs = [seeding.np_random(self._pending_seed + e)[0] for e in range(self.copies)]
            self._pending_seed = None
        self._state, self._last = self._fresh(np.ones(self.copies, bool), None)
        self._cycles = np.zeros(self.copies, dtype=np.int64)
        zero = np.zeros((self.copies, self.n), bool)
        self.reset_infos = self._infos(np.zeros((self.copies, self.n, 2)), zero)
        return self._observe(self._state, self._last)

    def _infos(self, u_ref: np.ndarray, clipped: np.ndarray) -> list[dict[str, Any]]:
        if not self.full_infos:
            return [{} for _ in range(self.num_envs)]
        assert self._state is not None
        return robot_infos(self.world, self._state, self._last, u_ref, clipped, range(self.copies))

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions ``(num_envs * N, 2)`` for :meth:`step_wait`."""
        self._actions = actions

    def _decode(self) -> tuple[np.ndarray, np.ndarray]:
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        act = np.asarray(self._actions, dtype=np.float64)
        if act.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {act.shape}")
        bad = ~np.all(np.isfinite(act), axis=-1)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(
                f"action of sub-env {k} (copy {k // self.n}, robot_{k % self.n}) "
                f"contains NaN or inf: {act[k].tolist()}"
            )
        return clip_actions(act.reshape(self.copies, self.n, 2))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Advance every copy; auto-reset the copies whose episode ended."""
        action, clipped = self._decode()
        state = self._state
        assert state is not None
        opt = self.options
        u_ref = reference(self.world, state, action, opt.action_mode)
        new_state, out = step(self.world, state, u_ref, opt.backend, opt.solver, opt.safety_filter)
        self._state = new_state
        self.last_state, self.last_output = new_state, out  # before any auto-reset
        self._cycles += 1
        self._last = {"u": out.u, "h": out.h, "warning": out.events.warning, "out": out}
        reward = rewards(self.world, new_state, out.u, out.events, opt.reward).reshape(-1)
        obs = self._observe(new_state, self._last)
        term = new_state.finished
        trunc = (self._cycles >= self.max_cycles) & ~term
        ended = term | trunc
        infos = self._infos(u_ref, clipped)
        if np.any(ended):
            for k in np.flatnonzero(np.repeat(ended, self.n)):
                infos[k]["terminal_observation"] = obs[k].copy()
                infos[k]["TimeLimit.truncated"] = bool(trunc[k // self.n])
            self._state, fresh = self._fresh(ended, new_state)
            self._last = {
                key: np.where(ended.reshape((-1,) + (1,) * (v.ndim - 1)), v, self._last[key])
                for key, v in fresh.items()
            }
            self._cycles = np.where(ended, 0, self._cycles)
            obs = self._observe(self._state, self._last)
        dones = np.repeat(ended, self.n)
        return obs, reward.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy ``e`` with ``seed + e`` at the next ``reset``."""
        self._pending_seed = seed
        return [None if seed is None else seed + e for e in range(self.copies)]

    def close(self) -> None:
        """Nothing to release."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The attribute of the (shared) environment, once per selected sub-env."""
        return [getattr(self, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute of the shared environment."""
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the shared environment once per selected sub-env."""
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """No gymnasium wrappers are involved."""
        return [False] * len(list(self._get_indices(indices)))


def make_vec_env(
    scenario: str | Scenario = "paper_s1", num_envs: int = 1, **options: Any
) -> SplitCBFVecEnv:
    """A :class:`SplitCBFVecEnv`; options as for the PettingZoo env plus ``full_infos``."""
    return SplitCBFVecEnv(scenario, num_envs, **options)
