"""A training output folder of either engine: its ``config.json`` and the policy it trained.

``splitcbf train`` writes ``config.json`` into its output folder with ``engine`` = ``"sb3"``
(``model.zip`` beside it) or ``"rllib"`` (the shared RLModule in ``model/``, checkpoints in
``checkpoints/``). A policy path is that folder or a model inside it: an SB3 ``.zip`` file, or an
RLlib checkpoint or RLModule folder; ``config.json`` is looked up in the path's folder and the
folders above it.

Loading a model is loading code: an RLlib checkpoint is a pickle (the module's class, its
constructor arguments and its state), so :func:`load_policy` loads one only with
``trust_model``; an SB3 model loads without running its pickles (:mod:`.sb3_policy`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from splitcbf_env.agents.base import Policy
from splitcbf_env.agents.registry import PolicyError, unknown_policy
from splitcbf_env.outputs import read_json

__all__ = ["ENGINES", "check_trust", "load_policy", "training_config"]

ENGINES = ("sb3", "rllib")
"""The training engines; ``config.json``'s ``engine`` (absent: ``"sb3"``, older outputs)."""

_DEFAULT_MODEL = {"sb3": "model.zip", "rllib": "model"}


def training_config(path: Path) -> tuple[Path, dict[str, Any]]:
    """The model and ``config.json`` of a training output folder or of a model inside it."""
    path = Path(path)
    if not path.exists():
        raise unknown_policy(str(path))
    for folder in [path, *path.parents][:8]:
        config_file = folder / "config.json"
        if folder.is_dir() and config_file.is_file():
            break
    else:
        raise PolicyError(
            f"--policy {path}: no config.json in it or above it (a model needs the config.json "
            "that `splitcbf train` writes into its output folder)"
        )
    config = read_json(config_file)
    engine = config.get("engine", "sb3")
    if engine not in ENGINES:
        raise PolicyError(f"--policy {path}: {config_file} names an unknown engine {engine!r}")
    model = folder / _DEFAULT_MODEL[engine] if path == folder else path
    if not model.exists():
        raise PolicyError(f"--policy {path}: no model {model} (did the {engine} run finish?)")
    return model, {**config, "engine": engine}


def check_trust(path: Path, engine: str, trust_model: bool) -> None:
    """Refuse a model of ``engine`` whose loading runs code, unless ``trust_model``."""
    if engine == "rllib" and not trust_model:
        raise PolicyError(
            f"--policy {path}: an RLlib checkpoint is a pickle and loading it runs code from "
            "the files: pass --trust-model if you trust it"
        )


def load_policy(path: Path, trust_model: bool = False) -> Policy:
    """The trained policy at ``path``, for the engine its ``config.json`` names.

    ``trust_model`` allows loading that runs code from the files (see the module docstring).
    """
    engine = training_config(path)[1]["engine"]
    check_trust(path, engine, trust_model)
    if engine == "rllib":
        from .rllib_policy import RLlibPolicy

        return RLlibPolicy(path)
    from .sb3_policy import SB3Policy

    return SB3Policy(path, trust_model)
