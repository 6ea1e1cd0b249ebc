"""One registry of policies for the CLI, evaluation, tests and examples.

A policy spec is a built-in name (:data:`POLICIES`), a trained model of either engine (a
training output folder or a model inside it; its ``config.json`` names the engine), or
``module:Class`` / ``path/to/file.py:Class`` naming a user's own :class:`~.base.Policy` class,
constructed as ``Class(env)``. ``module`` is imported from ``PYTHONPATH`` and the installed
packages, never implicitly from the current folder (``python -m`` puts it first on
``sys.path``); the attribute must be a class with the policy's methods and signatures.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from splitcbf_env.errors import UsageError

from .adversarial import AdversarialPolicy
from .base import Policy, core_env
from .cbf import CBFBaseline
from .frontier import FrontierPolicy
from .nearest import NearestTaskPolicy
from .oracle import OraclePolicy
from .random_policy import RandomPolicy

__all__ = ["POLICIES", "PolicyError", "make_policy", "policy_action_mode", "unknown_policy"]


class PolicyError(UsageError):
    """A policy spec names nothing that can be loaded; the message says what was tried."""


POLICIES: dict[str, tuple[Callable[[Any], Policy], str]] = {
    "cbf": (CBFBaseline, "coverage"),
    "nearest": (NearestTaskPolicy, "velocity"),
    "random": (lambda env: RandomPolicy(0), "coverage"),
    "adversarial": (AdversarialPolicy, "velocity"),
    "oracle": (OraclePolicy, "velocity"),
    "frontier": (FrontierPolicy, "velocity"),
}
"""Built-in policies: name -> (factory taking the env, the action mode it needs)."""


def policy_action_mode(spec: str) -> str | None:
    """The action mode a built-in policy needs (None for models and user classes)."""
    entry = POLICIES.get(spec)
    return None if entry is None else entry[1]


def _import_module(spec: str, name: str) -> ModuleType:
    """Import ``name`` with the current folder off ``sys.path`` unless ``PYTHONPATH`` names it."""
    cwd = Path.cwd().resolve()
    named = {Path(p).resolve() for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p}
    implicit = {p for p in sys.path if Path(p).resolve() == cwd and cwd not in named}
    saved = sys.path[:]
    sys.path[:] = [p for p in saved if p not in implicit]
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise PolicyError(
            f"--policy {spec}: cannot import module {name!r} ({exc}; the current folder is not "
            "searched: put the module's folder on PYTHONPATH or name its file, "
            f"path/to/{name}.py:Class)"
        ) from None
    finally:
        sys.path[:] = saved


def _import_file(spec: str, path: Path) -> ModuleType:
    """Run the Python file ``path`` as a module of its own."""
    name = f"_splitcbf_policy_{path.stem}"
    found = importlib.util.spec_from_file_location(name, path)
    if not path.is_file() or found is None or found.loader is None:
        raise PolicyError(f"--policy {spec}: no Python file {path}")
    module = importlib.util.module_from_spec(found)
    sys.modules[name] = module  # dataclasses and pickling look the module up by name
    found.loader.exec_module(module)
    return module


def _accepts(fn: Any, *args: Any) -> bool:
    """Whether ``fn`` can be called with ``args`` (True when it has no signature to read)."""
    try:
        inspect.signature(fn).bind(*args)
    except TypeError:
        return False
    except ValueError:
        return True
    return True


def _policy_class(spec: str, cls: Any) -> type:
    """``cls`` if it is a policy class: ``Class(env)``, ``__call__(obs, info)``, ``reset(seed)``."""
    if not isinstance(cls, type):
        raise PolicyError(
            f"--policy {spec}: a {type(cls).__name__}, not a policy class (one built as "
            "Class(env) with __call__(obs, info) and reset(seed))"
        )
    methods = {"__call__": ("obs", "info"), "reset": ("seed",)}
    for method, args in methods.items():
        fn = next((vars(k)[method] for k in cls.__mro__ if method in vars(k)), None)
        if fn is None or not _accepts(fn, None, *args):
            raise PolicyError(
                f"--policy {spec}: class {cls.__name__} is not a policy: it needs "
                f"{method}(self, {', '.join(args)})"
            )
    if not _accepts(cls, None):
        raise PolicyError(f"--policy {spec}: class {cls.__name__} is not built as Class(env)")
    return cls


def _user_class(spec: str, env: Any) -> Policy:
    """``module:Class`` or ``path/to/file.py:Class`` (see the module docstring), built for env."""
    target, _, class_name = spec.rpartition(":")
    file = target.endswith(".py")
    module = _import_file(spec, Path(target)) if file else _import_module(spec, target)
    cls = getattr(module, class_name, None)
    if cls is None:
        raise PolicyError(f"--policy {spec}: module {target!r} has no {class_name!r}")
    policy: Policy = _policy_class(spec, cls)(env)
    return policy


def make_policy(spec: str, env: Any, trust_model: bool = False) -> Policy:
    """The policy named by ``spec`` for ``env`` (see the module docstring).

    ``trust_model`` allows a model whose loading runs code from its files (an RLlib checkpoint,
    an SB3 model with pickled policy keywords; ``--trust-model``).
    """
    if spec in POLICIES:
        try:
            return POLICIES[spec][0](env)
        except ValueError as exc:  # a built-in that cannot run this env (e.g. its action mode)
            raise PolicyError(f"--policy {spec}: {exc}") from None
    if ":" in spec and not Path(spec).exists():
        return _user_class(spec, env)
    if Path(spec).exists():
        from splitcbf_env.training.trained import load_policy

        model = load_policy(Path(spec), trust_model)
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
