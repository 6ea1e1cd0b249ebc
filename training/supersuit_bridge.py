"""The only SuperSuit bridge: PettingZoo parallel env -> SB3 ``VecEnv`` with parameter sharing.

SuperSuit 3.11's SB3 wrapper breaks two things, both fixed here:

- ``PPO(..., seed=s)`` calls ``env.seed(s)``, which the gymnasium-based concat env lacks: the
  wrapper stores the seed and forwards it to the next ``reset`` (SB3's ``seed`` contract);
- truncation is merged into ``dones`` without ``TimeLimit.truncated``: the wrapper sets it, so
  SB3 bootstraps at the time limit instead of treating it as a terminal state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import supersuit as ss
from supersuit.vector.sb3_vector_wrapper import SB3VecEnvWrapper

__all__ = ["SeededSB3VecEnv", "supersuit_vec_env"]


class SeededSB3VecEnv(SB3VecEnvWrapper):
    """SuperSuit's SB3 wrapper with working ``seed()`` and ``TimeLimit.truncated``."""

    _pending_seed: int | None = None

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Store the seed for the next ``reset`` (sub-env i gets ``seed + i``)."""
        self._pending_seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        """Reset all sub-envs, applying a pending seed once."""
        seed, self._pending_seed = self._pending_seed, None
        obs, self.reset_infos = self.venv.reset(seed=seed)
        return obs

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step and mark truncations for SB3's bootstrapping."""
        obs, rew, term, trunc, infos = self.venv.step_wait()
        for i, info in enumerate(infos):
            info["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
        return obs, rew, np.logical_or(term, trunc), infos


def supersuit_vec_env(make_env: Callable[[], Any], num_envs: int = 1) -> SeededSB3VecEnv:
    """``num_envs`` copies of a parallel env, every robot a sub-environment (parameter sharing)."""
    venv = ss.pettingzoo_env_to_vec_env_v1(make_env())
    venv = ss.concat_vec_envs_v1(venv, num_envs, num_cpus=0, base_class="gymnasium")
    return SeededSB3VecEnv(venv)
