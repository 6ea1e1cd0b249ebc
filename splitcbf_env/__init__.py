"""splitcbf-env: split time-varying control barrier functions for multi-robot deadline tasks.

The environments and the filter are imported on first use (``splitcbf_env.parallel_env``, ...),
so the core and the ``splitcbf simulate`` job do not load PettingZoo or stable-baselines3:

- ``SafetyFilter``: the filter as an object for a user's own loop (:mod:`splitcbf_env.filter`);
- ``BatchedEnv``: B copies x N robots, the one place an env step is composed;
- ``parallel_env``, ``env``, ``raw_env``: PettingZoo parallel / AEC (wrapped, unwrapped);
- ``gym_env``: a Gymnasium ``Env`` with one joint action for every robot (single-agent RL);
- ``make_vec_env``: the stable-baselines3 ``VecEnv`` (needs stable-baselines3).

``agents/`` and ``training/`` of the repository are installed as ``splitcbf_env.agents`` and
``splitcbf_env.training``.
"""

from __future__ import annotations

import importlib
from typing import Any

from .config import Scenario, ScenarioError, load_scenario
from .safety.problem import FilterStatus, RowKind

__all__ = [
    "BatchedEnv",
    "FilterBackend",
    "FilterInputError",
    "FilterStatus",
    "RowKind",
    "SafetyFilter",
    "Scenario",
    "ScenarioError",
    "env",
    "gym_env",
    "load_scenario",
    "make_vec_env",
    "parallel_env",
    "raw_env",
]
__version__ = "0.2.0"

_LAZY = {
    "FilterBackend": "splitcbf_env.safety.backend",
    "FilterInputError": "splitcbf_env.fused.layout",
    "SafetyFilter": "splitcbf_env.filter",
    "BatchedEnv": "splitcbf_env.envs.batched",
    "parallel_env": "splitcbf_env.envs.parallel_env",
    "env": "splitcbf_env.envs.parallel_env",
    "raw_env": "splitcbf_env.envs.parallel_env",
    "gym_env": "splitcbf_env.envs.gym_env",
    "make_vec_env": "splitcbf_env.envs.vec_env",
}


def __getattr__(name: str) -> Any:
    """Import the environments and the filter on first use."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'splitcbf_env' has no attribute {name!r}")
