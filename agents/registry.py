"""One registry of policies for the CLI, evaluation, tests and examples.

A policy spec is a built-in name (:data:`POLICIES`), a trained model of either engine (a
training output folder or a model inside it; its ``config.json`` names the engine), or
``module:Class`` naming a user's own :class:`~.base.Policy` class, constructed as ``Class(env)``.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from splitcbf_env.errors import UsageError

from .adversarial import AdversarialPolicy
from .base import Policy, core_env
from .cbf import CBFBaseline
from .nearest import NearestTaskPolicy
from .random_policy import RandomPolicy

__all__ = ["POLICIES", "PolicyError", "make_policy", "policy_action_mode", "unknown_policy"]


class PolicyError(UsageError):
    """A policy spec names nothing that can be loaded; the message says what was tried."""


POLICIES: dict[str, tuple[Callable[[Any], Policy], str]] = {
    "cbf": (CBFBaseline, "coverage"),
    "nearest": (NearestTaskPolicy, "velocity"),
    "random": (lambda env: RandomPolicy(0), "coverage"),
    "adversarial": (AdversarialPolicy, "velocity"),
}
"""Built-in policies: name -> (factory taking the env, the action mode it needs)."""


def policy_action_mode(spec: str) -> str | None:
    """The action mode a built-in policy needs (None for models and user classes)."""
    entry = POLICIES.get(spec)
    return None if entry is None else entry[1]


def _user_class(spec: str, env: Any) -> Policy:
    module_name, _, class_name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise PolicyError(
            f"--policy {spec}: cannot import module {module_name!r} ({exc})"
        ) from None
    cls = getattr(module, class_name, None)
    if cls is None:
        raise PolicyError(f"--policy {spec}: module {module_name!r} has no {class_name!r}")
    policy: Policy = cls(env)
    return policy


def make_policy(spec: str, env: Any) -> Policy:
    """The policy named by ``spec`` for ``env`` (see the module docstring)."""
    if spec in POLICIES:
        return POLICIES[spec][0](env)
    if ":" in spec and not Path(spec).exists():
        return _user_class(spec, env)
    if Path(spec).exists():
        from splitcbf_env.training.trained import load_policy

        model = load_policy(Path(spec))
        check = getattr(model, "check", None)
        if check is not None:
            check(core_env(env).obs_dim)
        return model
    raise unknown_policy(spec)


def unknown_policy(spec: str) -> PolicyError:
    """The error for a spec that is no built-in, no existing path and no module:Class."""
    close = difflib.get_close_matches(spec, list(POLICIES), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return PolicyError(
        f"--policy {spec!r} is not a built-in policy ({', '.join(POLICIES)}), an existing "
        f"model path or module:Class{hint}"
    )
