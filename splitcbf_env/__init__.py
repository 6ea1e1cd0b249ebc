"""splitcbf-env: split time-varying control barrier functions for multi-robot deadline tasks.

``parallel_env``, ``env`` and ``raw_env`` build the PettingZoo environment (imported lazily so the
core and the ``splitcbf simulate`` job do not load PettingZoo).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .config import Scenario, ScenarioError, load_scenario

# The repository's top-level agents/ and training/ are installed as splitcbf_env.agents and
# splitcbf_env.training. When this package is imported from a source checkout instead (e.g.
# `python -m pytest` puts the checkout first on sys.path), let those two folders resolve too.
_ROOT = Path(__file__).resolve().parent.parent
if (_ROOT / "pyproject.toml").is_file() and not (Path(__file__).parent / "agents").exists():
    __path__.append(str(_ROOT))

__all__ = [
    "Scenario",
    "ScenarioError",
    "env",
    "load_scenario",
    "make_vec_env",
    "parallel_env",
    "raw_env",
]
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


def make_vec_env(scenario: Any = "paper_s1", num_envs: int = 1, **options: Any) -> Any:
    """stable-baselines3 ``VecEnv`` of ``num_envs`` batched copies (needs stable-baselines3).

    See :class:`splitcbf_env.envs.vec_env.SplitCBFVecEnv`.
    """
    from .envs.vec_env import make_vec_env as make

    return make(scenario, num_envs, **options)
