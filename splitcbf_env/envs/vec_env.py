"""A stable-baselines3 ``VecEnv`` over the batched core: every robot of every copy is a sub-env.

A thin adapter over :class:`~splitcbf_env.envs.batched.BatchedEnv` with B = num_envs copies:
sub-environment ``e * N + i`` is robot ``i`` of copy ``e`` with parameter sharing, as SuperSuit's
conversion gives, but with no Python loop over envs or robots in ``step`` (only the per-copy
seeded draws of ``randomize`` at episode resets, and the list of info dicts SB3 requires, loop).

Seeding follows SB3: ``seed(s)`` applies at the next ``reset``, copy ``e`` drawing from
``np_random(s + e)``, exactly as ``SplitCBFParallelEnv.reset(seed=s + e)`` would, so with the same
actions observations, rewards and (with ``full_infos=True``) infos equal the PettingZoo env's.
Copies auto-reset when they terminate or reach ``max_cycles``; SB3's ``terminal_observation`` and
``TimeLimit.truncated`` are set then. ``last`` holds the latest step's
:class:`~splitcbf_env.envs.batched.Transition`, before any auto-reset. Observations are fresh
(writable) arrays. With ``render_mode="rgb_array"``, ``get_images()`` gives every sub-env its
copy's frame and ``render()`` tiles one frame per copy, so SB3's ``VecVideoRecorder`` works.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, tile_images

from ..config import Scenario
from .batched import BatchedEnv, Transition
from .infos import robot_dicts
from .inputs import as_actions, check_seed

__all__ = ["SplitCBFVecEnv", "make_vec_env"]


class SplitCBFVecEnv(VecEnv):
    """``num_envs`` batched copies of a scenario as an SB3 ``VecEnv`` of ``num_envs * N`` robots.

    Args:
        scenario: built-in name, TOML path or Scenario.
        num_envs: number of copies B.
        full_infos: give every sub-env the PettingZoo env's info dict every step (slower);
            otherwise infos are empty except for SB3's keys at episode ends.
        render_mode: ``None`` or ``"rgb_array"``.
        options: :class:`~splitcbf_env.envs.batched.BatchedEnv` keywords (action_mode, backend,
            max_cycles, randomize, failure_rate, observation, reward,
            randomize_targets).
    """

    def __init__(
        self,
        scenario: str | Path | Scenario = "paper_s1",
        num_envs: int = 1,
        full_infos: bool = False,
        render_mode: str | None = None,
        **options: Any,
    ) -> None:
        """Validate and build the batch (see class docstring)."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.core = BatchedEnv(scenario, num_envs, **options)
        self.copies, self.n = num_envs, self.core.n_robots
        self.full_infos = full_infos
        self._renderers: list[Any] = []
        self.render_mode = render_mode  # read by VecEnv.__init__
        super().__init__(
            num_envs * self.n,
            spaces.Box(-1.0, 1.0, (self.core.obs_dim,), np.float32),
            spaces.Box(-1.0, 1.0, (2,), np.float32),
        )
        # as the PettingZoo env; read by VecVideoRecorder (SB3 types metadata's values as lists)
        self.metadata["render_fps"] = 20  # type: ignore[assignment]
        self._pending_seed: int | None = None
        self._actions: np.ndarray | None = None
        self.last: Transition | None = None

    def _infos(self, tr: Transition) -> list[dict[str, Any]]:
        if not self.full_infos:
            return [{} for _ in range(self.num_envs)]
        return robot_dicts(tr.info)

    def reset(self) -> np.ndarray:
        """Reset every copy (applying a pending seed once) and return the observations."""
        seed, self._pending_seed = self._pending_seed, None
        tr = self.core.reset(seed=seed)
        self.reset_infos = self._infos(tr)
        return tr.obs.reshape(self.num_envs, -1).copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions ``(num_envs * N, 2)`` for :meth:`step_wait`."""
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Advance every copy; auto-reset the copies whose episode ended."""
        act = as_actions(self._actions, (self.num_envs, 2), "actions")
        tr = self.core.step(act.reshape(self.copies, self.n, 2))
        self.last = tr
        obs = tr.obs.reshape(self.num_envs, -1).copy()
        infos = self._infos(tr)
        ended = tr.done
        if np.any(ended):
            for k in np.flatnonzero(np.repeat(ended, self.n)):
                infos[k]["terminal_observation"] = obs[k].copy()
                infos[k]["TimeLimit.truncated"] = bool(tr.truncated[k // self.n])
            obs = self.core.reset(mask=ended).obs.reshape(self.num_envs, -1).copy()
        dones = np.repeat(ended, self.n)
        return obs, tr.reward.reshape(-1).astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed copy ``e`` with ``seed + e`` at the next ``reset`` (an int >= 0 or None)."""
        self._pending_seed = check_seed(seed)
        return [None if seed is None else seed + e for e in range(self.copies)]

    def _frames(self) -> list[np.ndarray]:
        """One frame per copy (``render_mode="rgb_array"``)."""
        if self.render_mode != "rgb_array":
            raise RuntimeError("frames need render_mode='rgb_array'")
        from ..render import Renderer
        from .frames import copy_frame

        if not self._renderers:
            self._renderers = [Renderer(self.core.scenario) for _ in range(self.copies)]
        return [copy_frame(r, self.core, e) for e, r in enumerate(self._renderers)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Every sub-env's frame: the frame of its copy (robots of a copy share it)."""
        return [frame for frame in self._frames() for _ in range(self.n)]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """``rgb_array``: one frame per copy, tiled (SB3 would tile one per robot)."""
        if self.render_mode != "rgb_array" or mode not in (None, "rgb_array"):
            return super().render(mode)
        return tile_images(self._frames())

    def close(self) -> None:
        """Release the renderers."""
        for renderer in self._renderers:
            renderer.close()
        self._renderers = []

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
    scenario: str | Path | Scenario = "paper_s1", num_envs: int = 1, **options: Any
) -> SplitCBFVecEnv:
    """A :class:`SplitCBFVecEnv`; options as for the PettingZoo env plus ``full_infos``."""
    return SplitCBFVecEnv(scenario, num_envs, **options)
