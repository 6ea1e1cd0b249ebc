"""Measurements 2 and 3: env-steps/s of one PettingZoo env and of batched envs, with baselines.

Every env gets zero actions: ours proposes no coverage velocity, so the filtered deadline pull
drives the robots; MPE2 and VMAS apply no force. The PettingZoo envs are reset when
``env.agents`` is empty, our vectorized env auto-resets, and VMAS ``navigation`` (no
``max_steps``, goals never reached with zero actions) never ends.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from .common import optional_import, rate

__all__ = [
    "ROBOTS",
    "mpe2_single",
    "ours_batch",
    "ours_single",
    "vec_rate",
    "vmas_batch",
]

ROBOTS = 5  # paper_s1 has five robots; every baseline is built with five agents
SCENARIO = "paper_s1"


def _parallel_rate(env: Any, actions: dict[str, np.ndarray], seconds: float) -> dict[str, Any]:
    env.reset(seed=0)

    def step() -> None:
        if not env.agents:
            env.reset()
        env.step(actions)

    return rate(step, seconds)


def ours_single(seconds: float) -> dict[str, Any]:
    """``splitcbf_env.parallel_env("paper_s1")``: filter on, coverage mode, zero actions."""
    import splitcbf_env  # imported where used: the baselines' processes must not load it

    env = splitcbf_env.parallel_env(SCENARIO)
    out = _parallel_rate(env, {a: np.zeros(2) for a in env.possible_agents}, seconds)
    return {**out, "max_cycles": env.max_cycles}


MPE2_SPREAD = ("mpe2.simple_spread_v4", "mpe2.simple_spread_v3")  # mpe2 1.2 renamed v3 to v4


def mpe2_single(seconds: float, max_cycles: int) -> dict[str, Any]:
    """MPE2 ``simple_spread`` (v4, or v3 before mpe2 1.2) with N = 5 continuous agents, episodes
    as long as ours."""
    spread = optional_import(*MPE2_SPREAD)
    env = spread.parallel_env(N=ROBOTS, continuous_actions=True, max_cycles=max_cycles)
    actions = {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.possible_agents}
    out = _parallel_rate(env, actions, seconds)
    return {**out, "max_cycles": max_cycles, "module": spread.__name__}


def ours_batch(envs: int) -> tuple[Any, np.ndarray]:
    """``make_vec_env("paper_s1", envs)`` after reset, and zero actions ``(envs * 5, 2)``."""
    import splitcbf_env

    optional_import("stable_baselines3")  # make_vec_env's optional dependency
    env = splitcbf_env.make_vec_env(SCENARIO, envs)
    env.reset()
    return env, np.zeros((envs * ROBOTS, 2), np.float32)


def core_batch(envs: int) -> tuple[Any, np.ndarray]:
    """``BatchedEnv("paper_s1", envs)`` after reset, zero actions ``(envs, 5, 2)``.

    The batched env itself, without the SB3 adapter (so without torch).
    """
    from splitcbf_env.envs.batched import BatchedEnv

    env = BatchedEnv(SCENARIO, envs)
    env.reset(seed=0)
    return env, np.zeros((envs, ROBOTS, 2))


def vmas_batch(envs: int) -> tuple[Any, list[Any]]:
    """VMAS ``navigation`` with 5 agents on the CPU after reset, and zero actions."""
    torch, vmas = optional_import("torch"), optional_import("vmas")
    env = vmas.make_env(
        "navigation", num_envs=envs, device="cpu", continuous_actions=True, n_agents=ROBOTS
    )
    env.reset()
    return env, [torch.zeros(envs, 2) for _ in range(ROBOTS)]


def vec_rate(batch: Callable[[int], tuple[Any, Any]], envs: int, seconds: float) -> dict[str, Any]:
    """Env-steps/s (envs x steps / s) of ``envs`` batched envs built by ``batch``."""
    env, actions = batch(envs)
    out = rate(lambda: env.step(actions), seconds)
    return {**out, "envs": envs, "env_steps_per_second": envs * out["per_second"]}
