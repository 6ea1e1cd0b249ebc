"""A Gymnasium single-agent view: one controller drives every robot (joint control).

A thin adapter over :class:`~splitcbf_env.envs.batched.BatchedEnv` with one copy, for
single-agent libraries (stable-baselines3, anything that takes a ``gymnasium.Env``):

| property | value |
|---|---|
| observation | ``Box(-1, 1, (N * D,), float32)``: every robot's observation concatenated in robot order (the PettingZoo env's ``state()``) |
| action | ``Box(-1, 1, (N * 2,), float32)``: robot i's action is entries ``2i:2i+2`` (meaning as in the PettingZoo env: ``action_mode``) |
| reward | the mean of the robots' rewards; with the default team reward every robot's reward, so returns compare with the multi-agent envs' |
| terminated / truncated | every task resolved and every target detected / ``max_cycles`` reached |
| info | the numeric infos with a leading robot axis ``(N, ...)`` (:mod:`splitcbf_env.envs.infos`) |

A failed robot stands still (docs/model.md §9.1): its action entries are ignored, but they are
validated like the others. Finite actions outside [-1, 1] are clipped and flagged in
``info["action_clipped"]``; NaN/inf or a wrong shape raise ``ValueError``. ``reset(seed=s)``
draws the starts (``randomize``) and random failures (``failure_rate``) exactly as
``parallel_env(...).reset(seed=s)`` does, so both envs give the same episode for the same
actions. Stepping after the episode ended raises until ``reset``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from ..config import Scenario
from .batched import BatchedEnv, Transition

__all__ = ["SplitCBFGymEnv", "gym_env"]


class SplitCBFGymEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The scenario as a ``gymnasium.Env`` with one joint action (see module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        options: :class:`~splitcbf_env.envs.batched.BatchedEnv` keywords (action_mode, backend,
            max_cycles, randomize, failure_rate, observation, reward, engine).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, scenario: str | Path | Scenario = "paper_s1", **options: Any) -> None:
        """Validate the options and build the spaces."""
        self.core = BatchedEnv(scenario, 1, **options)
        n, d = self.core.n_robots, self.core.obs_dim
        self.observation_space = spaces.Box(-1.0, 1.0, (n * d,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n * 2,), np.float32)
        self._ended = True

    def _view(self, tr: Transition) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return tr.obs[0].reshape(-1), {k: v[0].copy() for k, v in tr.info.items()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start an episode; ``seed`` seeds the starts and failures (module docstring)."""
        super().reset(seed=seed)
        self._ended = False
        return self._view(self.core.reset(seed=seed))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, np.ndarray]]:
        """Apply the joint action ``(N * 2,)``: robot i's action is ``action[2i:2i+2]``."""
        if self._ended:
            raise RuntimeError("call reset() before step(): no episode is running")
        n = self.core.n_robots
        try:
            act = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be numeric with shape ({2 * n},)") from None
        if act.shape != (2 * n,):
            raise ValueError(f"action must have shape ({2 * n},), got {act.shape}")
        tr = self.core.step(act.reshape(1, n, 2))
        terminated, truncated = bool(tr.terminated[0]), bool(tr.truncated[0])
        self._ended = terminated or truncated
        obs, info = self._view(tr)
        return obs, float(np.mean(tr.reward[0])), terminated, truncated, info


gym_env = SplitCBFGymEnv
"""The Gymnasium joint-control env (the class itself, so ``help(gym_env)`` shows the options)."""
