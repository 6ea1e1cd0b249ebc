"""The batched policy protocol, its PettingZoo dict adapter and the one rollout loop."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from splitcbf_env.envs.batched import BatchedEnv, Transition

__all__ = ["DictPolicy", "EnvPolicy", "Policy", "core_env", "rollout"]


class Policy(Protocol):
    """Maps observations ``(B, N, D)`` (and the numeric infos) to actions ``(B, N, 2)``."""

    def __call__(self, obs: np.ndarray, info: Mapping[str, np.ndarray]) -> np.ndarray:
        """Actions in [-1, 1] for every robot of every copy."""
        ...

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (reseed if the policy is random)."""
        ...


def core_env(env: Any) -> BatchedEnv:
    """The :class:`BatchedEnv` behind any of the project's envs (wrapped AEC included)."""
    for candidate in (env, getattr(env, "unwrapped", None), getattr(env, "env", None)):
        if isinstance(candidate, BatchedEnv):
            return candidate
        core = getattr(candidate, "core", None)
        if isinstance(core, BatchedEnv):
            return core
    raise TypeError(f"not a splitcbf environment: {type(env).__name__}")


class EnvPolicy:
    """Base of the deterministic baselines that read an env's world and observation layout."""

    def __init__(self, env: Any) -> None:
        """Bind to any of the project's envs."""
        core = core_env(env)
        self.world, self.layout, self.action_mode = core.world, core.layout, core.action_mode

    def reset(self, seed: int | None = None) -> None:
        """Deterministic: nothing to reset."""
        del seed


class DictPolicy:
    """A batched :class:`Policy` behind PettingZoo's dicts: ``policy(observations, infos)``."""

    def __init__(self, policy: Policy, env: Any) -> None:
        """Wrap ``policy`` for ``env`` (a PettingZoo parallel env of this project)."""
        self.policy = policy
        self.env = env
        self.agents = list(env.possible_agents)
        self.dim = core_env(env).obs_dim

    def reset(self, seed: int | None = None) -> None:
        """Reset the wrapped policy."""
        self.policy.reset(seed)

    def __call__(
        self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]
    ) -> dict[str, np.ndarray]:
        """Actions of the agents still in ``env.agents`` (a robot that failed this step is in
        ``observations`` but gets no action); absent agents are padded with zeros."""
        live = [a for a in self.agents if a in observations]
        obs = np.zeros((1, len(self.agents), self.dim), dtype=np.float32)
        info: dict[str, np.ndarray] = {}
        for key in infos[live[0]] if live else ():
            sample = np.asarray(infos[live[0]][key])
            info[key] = np.zeros((1, len(self.agents), *sample.shape), dtype=sample.dtype)
        for agent in live:
            i = self.agents.index(agent)
            obs[0, i] = observations[agent]
            for key, value in info.items():
                value[0, i] = infos[agent][key]
        actions = self.policy(obs, info)
        return {a: actions[0, self.agents.index(a)] for a in live if a in self.env.agents}


def rollout(env: BatchedEnv, policy: Policy, seed: int | None = None) -> list[Transition]:
    """Run every copy of ``env`` until its episode ends; the reset's transition comes first.

    Copies that ended keep stepping until the last one ends; read each copy up to its own end
    (``done``).
    """
    policy.reset(seed)
    tr = env.reset(seed=seed)
    steps = [tr]
    live = np.ones(env.num_envs, dtype=bool)
    while np.any(live):
        tr = env.step(policy(tr.obs, tr.info))
        steps.append(tr)
        live &= ~tr.done
    return steps
