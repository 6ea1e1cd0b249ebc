"""A trained RLlib module as a batched :class:`~splitcbf_env.agents.Policy` (needs ray[rllib])."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from gymnasium import spaces

from .trained import training_config

__all__ = ["MODULE_ID", "RLlibPolicy", "module_path"]

MODULE_ID = "shared"
"""The id of the one RLModule that every robot shares."""


def module_path(model: Path) -> Path:
    """The RLModule folder of ``model``: an RLModule folder or an algorithm checkpoint."""
    if (model / "learner_group").is_dir():
        return model / "learner_group" / "learner" / "rl_module" / MODULE_ID
    return model


class RLlibPolicy:
    """Deterministic actions of the shared RLModule (PPO or MAPPO): the distribution's mode.

    The action is clipped to [-1, 1], as RLlib's module-to-env connector does before the env
    sees it, so evaluation acts exactly as RLlib's own ``explore=False`` sampling. Loading runs
    the checkpoint's pickles: build one only from files you trust (``--trust-model``).
    """

    def __init__(self, path: Path) -> None:
        """Load a training output folder's ``model/`` (or a checkpoint inside it)."""
        from ray.rllib.core.rl_module.rl_module import RLModule

        model, self.config = training_config(Path(path).resolve())  # RLlib needs absolute paths
        self.module = RLModule.from_checkpoint(module_path(model))
        self._dist = self.module.get_inference_action_dist_cls()
        # a MAPPO module observes {"obs", "state"}; acting reads only "obs"
        self._keyed = isinstance(self.module.observation_space, spaces.Dict)

    def reset(self, seed: int | None = None) -> None:
        """Deterministic actions: nothing to reset."""
        del seed

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """The module's action for every robot of every copy ``(B, N, 2)``."""
        import torch

        flat = torch.from_numpy(np.array(obs, dtype=np.float32).reshape(-1, obs.shape[-1]))
        with torch.no_grad():
            out = self.module.forward_inference({"obs": {"obs": flat} if self._keyed else flat})
            actions = self._dist.from_logits(out["action_dist_inputs"]).to_deterministic().sample()
        return np.clip(np.asarray(actions), -1.0, 1.0).reshape(*obs.shape[:2], 2)
