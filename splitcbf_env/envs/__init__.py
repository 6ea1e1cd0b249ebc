"""PettingZoo entry points: ``parallel_env``, ``env`` (AEC with wrappers) and ``raw_env``."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import parallel_to_aec, wrappers
from pettingzoo.utils.env import AECEnv

from .parallel_env import ACTION_MODES, SplitCBFParallelEnv

__all__ = ["ACTION_MODES", "SplitCBFParallelEnv", "env", "parallel_env", "raw_env"]


def parallel_env(scenario: Any = "paper_s1", **options: Any) -> SplitCBFParallelEnv:
    """The parallel env; ``scenario`` is a built-in name, a TOML path or a Scenario."""
    return SplitCBFParallelEnv(scenario, **options)


def raw_env(scenario: Any = "paper_s1", **options: Any) -> AECEnv:
    """The AEC env converted by ``parallel_to_aec``, without wrappers."""
    return parallel_to_aec(parallel_env(scenario, **options))


def env(scenario: Any = "paper_s1", **options: Any) -> AECEnv:
    """The AEC env with PettingZoo's order-enforcing wrapper (errors before ``reset``)."""
    return wrappers.OrderEnforcingWrapper(raw_env(scenario, **options))
