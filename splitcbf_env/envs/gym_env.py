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
``info["action_clipped"]``; NaN/inf, non-numbers or a wrong shape raise
:class:`~splitcbf_env.envs.inputs.EnvInputError` (a ``ValueError``). ``render_mode="rgb_array"``
draws the PettingZoo env's frame. Observations and infos are fresh arrays. ``reset(seed=s)``
draws the starts (``randomize``) and random failures (``failure_rate``) exactly as
``parallel_env(...).reset(seed=s)`` does, so both envs give the same episode for the same
actions. Stepping after the episode ended raises until ``reset``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..config import Scenario
from .batched import BatchedEnv, Transition
from .inputs import as_actions, check_options, check_seed

__all__ = ["SplitCBFGymEnv", "gym_env"]


class SplitCBFGymEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The scenario as a ``gymnasium.Env`` with one joint action (see module docstring).

    Args:
        scenario: built-in name, TOML path or :class:`~splitcbf_env.config.Scenario`.
        render_mode: ``None`` or ``"rgb_array"``.
        options: :class:`~splitcbf_env.envs.batched.BatchedEnv` keywords (action_mode, backend,
            max_cycles, randomize, failure_rate, observation, reward,
            randomize_targets).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012 (gymnasium.Env declares it an instance variable)

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper_s1",
        render_mode: str | None = None,
        **options: Any,
    ) -> None:
        """Validate the options and build the spaces."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._renderer: Any = None
        self.core = BatchedEnv(scenario, 1, **options)
        n, d = self.core.n_robots, self.core.obs_dim
        self.observation_space = spaces.Box(-1.0, 1.0, (n * d,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (n * 2,), np.float32)
        self._ended = True

    def _view(self, tr: Transition) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        return tr.obs[0].reshape(-1).copy(), {k: v[0].copy() for k, v in tr.info.items()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Start an episode; ``seed`` seeds the starts and failures (module docstring)."""
        seed = check_seed(seed)
        check_options(options)
        super().reset(seed=seed)
        self._ended = False
        return self._view(self.core.reset(seed=seed))

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, np.ndarray]]:
        """Apply the joint action ``(N * 2,)``: robot i's action is ``action[2i:2i+2]``."""
        if self._ended:
            raise RuntimeError("call reset() before step(): no episode is running")
        n = self.core.n_robots
        tr = self.core.step(as_actions(action, (2 * n,), "action").reshape(1, n, 2))
        terminated, truncated = bool(tr.terminated[0]), bool(tr.truncated[0])
        self._ended = terminated or truncated
        obs, info = self._view(tr)
        return obs, float(np.mean(tr.reward[0])), terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]  # RenderFrame is unbound
        """``rgb_array``: the frame ``(H, W, 3)`` uint8; None without a render mode."""
        if self.render_mode is None:
            return None
        from ..render import Renderer
        from .frames import copy_frame

        if self._renderer is None:
            self._renderer = Renderer(self.core.scenario)
        return copy_frame(self._renderer, self.core, 0)

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickle everything but the renderer (rebuilt on demand), so copies continue exactly."""
        return {**self.__dict__, "_renderer": None}


gym_env = SplitCBFGymEnv
"""The Gymnasium joint-control env (the class itself, so ``help(gym_env)`` shows the options)."""
