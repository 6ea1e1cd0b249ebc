"""splitcbf-env: split time-varying control barrier functions for multi-robot deadline tasks.

``parallel_env``, ``env`` and ``raw_env`` build the PettingZoo environment (imported lazily so the
core and the ``splitcbf simulate`` job do not load PettingZoo).
"""

from __future__ import annotations

from typing import Any

from .config import Scenario, ScenarioError, load_scenario

__all__ = ["Scenario", "ScenarioError", "env", "load_scenario", "parallel_env", "raw_env"]
__version__ = "0.1.0"


def parallel_env(scenario: Any = "paper_s1", **options: Any) -> Any:
    """PettingZoo ``ParallelEnv`` (see :class:`splitcbf_env.envs.SplitCBFParallelEnv`)."""
    from .envs import parallel_env as make

    return make(scenario, **options)


def env(scenario: Any = "paper_s1", **options: Any) -> Any:
    """PettingZoo AEC env with the order-enforcing wrapper."""
    from .envs import env as make

    return make(scenario, **options)


def raw_env(scenario: Any = "paper_s1", **options: Any) -> Any:
    """PettingZoo AEC env from ``parallel_to_aec``, unwrapped."""
    from .envs import raw_env as make

    return make(scenario, **options)
