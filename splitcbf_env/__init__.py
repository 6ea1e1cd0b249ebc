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
