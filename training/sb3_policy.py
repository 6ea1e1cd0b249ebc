"""A trained stable-baselines3 model as a batched :class:`~splitcbf_env.agents.Policy`."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env.agents.registry import PolicyError

from .trained import training_config

__all__ = ["SB3Policy", "training_config"]


class SB3Policy:
    """Deterministic actions of a PPO or SAC model shared by every robot (parameter sharing)."""

    def __init__(self, path: Path) -> None:
        """Load a training output folder's ``model.zip`` (or a model file) and its config."""
        from stable_baselines3 import PPO, SAC

        model, self.config = training_config(path)
        algo: Any = {"ppo": PPO, "sac": SAC}[self.config["algo"]]
        self.model = algo.load(model, device="cpu")

    def check(self, obs_dim: int) -> None:
        """Refuse an env whose observations the model was not trained on (names the scenario)."""
        shape = self.model.observation_space.shape
        if shape != (obs_dim,):
            raise PolicyError(
                f"--policy: the model was trained on scenario {self.config.get('scenario')!r} "
                f"with observations of shape {shape}; this scenario's are ({obs_dim},): "
                "evaluate it on its own scenario (--scenario)"
            )

    def reset(self, seed: int | None = None) -> None:
        """Deterministic actions: nothing to reset."""
        del seed

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """The model's action for every robot of every copy ``(B, N, 2)``."""
        flat = obs.reshape(-1, obs.shape[-1])
        actions, _ = self.model.predict(flat, deterministic=True)
        return np.asarray(actions).reshape(*obs.shape[:2], 2)
