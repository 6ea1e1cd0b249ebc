"""A trained stable-baselines3 model as a batched :class:`~splitcbf_env.agents.Policy`.

A ``model.zip`` holds the policy's weights (``policy.pth``) and a JSON ``data`` file whose
non-JSON entries (the policy class, the spaces, the schedules) are cloudpickles: SB3's own
``load`` runs them, so a crafted file runs its code. By default :class:`SB3Policy` runs none of
them: it rebuilds the algorithm's ``MlpPolicy`` from the plain JSON entries (the policy keywords,
``use_sde``, the spaces' shapes and bounds) and loads the weights with
``torch.load(weights_only=True)``. ``trust_model`` (``--trust-model``) loads with SB3 instead,
which is needed only for a model whose policy keywords are themselves pickled.
"""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from splitcbf_env.agents.registry import PolicyError

from .trained import training_config

__all__ = ["SB3Policy", "load_sb3_weights", "one_line", "sb3_archive", "training_config"]

_PICKLED = ":serialized:"


def one_line(exc: BaseException) -> str:
    """An exception's message on one line, at most 200 characters (for a one-line error)."""
    return " ".join(str(exc).split())[:200]


def _untrusted(model: Path, what: str) -> PolicyError:
    return PolicyError(
        f"--policy {model}: {what}; loading it would run the pickled code in the file: pass "
        "--trust-model if you trust it"
    )


def _box(model: Path, data: dict[str, Any], key: str) -> Any:
    """The Box space ``data[key]`` from its plain JSON fields (never its pickle)."""
    from gymnasium.spaces import Box

    entry = data.get(key)
    try:
        low, high = float(entry["low_repr"]), float(entry["high_repr"])  # type: ignore[index]
        return Box(low, high, tuple(entry["_shape"]), np.dtype(entry["dtype"]).type)  # type: ignore[index]
    except (KeyError, TypeError, ValueError):
        raise _untrusted(model, f"its {key} is not a Box with scalar bounds") from None


def sb3_archive(model: Path, flag: str = "--policy") -> tuple[dict[str, Any], Any]:
    """The JSON settings (pickled entries left as text) and the policy weights of an SB3 model
    file, unpickling nothing (``torch.load(weights_only=True)``); errors name ``flag``."""
    import torch

    try:
        with zipfile.ZipFile(model) as archive:
            data = json.loads(archive.read("data"))
            weights = archive.read("policy.pth")
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
    except (
        OSError,
        KeyError,
        ValueError,
        RuntimeError,
        pickle.UnpicklingError,
        zipfile.BadZipFile,
    ) as exc:
        raise PolicyError(f"{flag} {model}: not an SB3 model file ({one_line(exc)})") from None
    if not isinstance(data, dict):
        raise PolicyError(f"{flag} {model}: not an SB3 model file (its data is not a mapping)")
    return data, state


def load_sb3_weights(model: Path, algo: str) -> Any:
    """``algo``'s ``MlpPolicy`` with the weights of ``model``, unpickling nothing."""
    from stable_baselines3 import PPO, SAC

    data, state = sb3_archive(model)
    kwargs = data.get("policy_kwargs", {})
    if not isinstance(kwargs, dict) or _PICKLED in kwargs:
        raise _untrusted(model, "its policy_kwargs are pickled")
    kwargs = {"use_sde": bool(data.get("use_sde", False)), **kwargs}  # SAC keeps use_sde in them
    algorithms: dict[str, type[PPO | SAC]] = {"ppo": PPO, "sac": SAC}
    policy_class = algorithms[algo].policy_aliases["MlpPolicy"]
    obs_space, act_space = (_box(model, data, key) for key in ("observation_space", "action_space"))
    try:
        policy = policy_class(obs_space, act_space, lambda _: 0.0, **kwargs)
        policy.load_state_dict(state)
    except (TypeError, RuntimeError, ValueError, AssertionError) as exc:
        raise _untrusted(
            model, f"its weights do not fit {algo.upper()}'s MlpPolicy ({one_line(exc)})"
        ) from None
    policy.set_training_mode(False)
    return policy


class SB3Policy:
    """Deterministic actions of a PPO or SAC model shared by every robot (parameter sharing)."""

    def __init__(self, path: Path, trust_model: bool = False) -> None:
        """Load a training output folder's ``model.zip`` (or a model file) and its config.

        ``trust_model`` loads it with SB3's ``load``, which runs the file's pickles.
        """
        model, self.config = training_config(path)
        algo = self.config["algo"]
        if trust_model:
            from stable_baselines3 import PPO, SAC

            loader: Any = {"ppo": PPO, "sac": SAC}[algo]
            self.policy = loader.load(model, device="cpu").policy
        else:
            self.policy = load_sb3_weights(model, algo)

    def check(self, obs_dim: int) -> None:
        """Refuse an env whose observations the model was not trained on (names the scenario)."""
        shape = self.policy.observation_space.shape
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
        actions, _ = self.policy.predict(flat, deterministic=True)
        return np.asarray(actions).reshape(*obs.shape[:2], 2)
