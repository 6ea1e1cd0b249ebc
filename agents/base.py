"""The policy protocol and a rollout helper."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

__all__ = ["EnvPolicy", "Policy", "rollout"]

Obs = dict[str, np.ndarray]
Infos = dict[str, dict[str, Any]]


class Policy(Protocol):
    """Maps the live agents' observations (and infos) to their actions."""

    def __call__(self, observations: Obs, infos: Infos) -> dict[str, np.ndarray]:
        """Actions for every agent in ``observations``."""
        ...

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (reseed if the policy is random)."""
        ...


class EnvPolicy:
    """Base of the deterministic baselines that read an env's world and observation layout."""

    def __init__(self, env: Any) -> None:
        """Bind to a (possibly wrapped) splitcbf parallel env."""
        self.env = getattr(env, "unwrapped", env)

    def reset(self, seed: int | None = None) -> None:
        """Deterministic: nothing to reset."""
        del seed


def rollout(env: Any, policy: Policy, seed: int | None = None) -> list[Infos]:
    """Run one episode of a parallel env; return the infos of every step (reset first)."""
    policy.reset(seed)
    obs, infos = env.reset(seed=seed)
    history = [infos]
    while env.agents:
        obs, _, _, _, infos = env.step(policy(obs, infos))
        history.append(infos)
    return history
