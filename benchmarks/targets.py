"""The speed targets of the second speed round: velocity-mode single env, PPO share, N scaling,
start-up.

- ``velocity_single``: ``parallel_env("paper_s1", action_mode="velocity")`` with zero actions,
  against MPE2 ``simple_spread`` N = 5 (:func:`benchmarks.envs.mpe2_single`).
- ``ppo_share``: SB3 PPO (``n_steps`` 128, ``batch_size`` 2048, other SB3 defaults, one torch
  thread) on ``make_vec_env("search", 32)``; the share of the wall time of ``learn`` spent inside
  the VecEnv's ``reset`` and ``step_wait``.
- ``ring_scaling``: one :class:`~splitcbf_env.envs.batched.BatchedEnv` (velocity mode, zero
  actions, the full env step) with N robots evenly spaced on a ring around one task (the ring's
  circumference grows with N, so the density along it is the same), sensing range 60.
- ``filter_call``: one :class:`~splitcbf_env.SafetyFilter` call on ``paper_s1`` at B = 1 (the
  exact backend, zero nominal velocities, the robots moved by the filter's answer and the time
  advanced by dt at every call, as a user's control loop does), and the bare compiled kernel of
  the same call (:func:`splitcbf_env.fused.user.filter_at` through its compiled entry).
- ``startup``: a fresh process from ``import splitcbf_env`` to the end of the first
  ``BatchedEnv.step``, with an empty numba cache directory (cold) and again with the cache the
  first run wrote (warm).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

import splitcbf_env
from splitcbf_env.config import Robot, Scenario, Sensing, Task

from .common import median_ms, optional_import
from .envs import SCENARIO, _parallel_rate

__all__ = [
    "filter_call",
    "ppo_share",
    "ring_scaling",
    "ring_scenario",
    "startup",
    "velocity_single",
]

RING_SPACING = 30.0  # arc length between neighbouring robots on the ring
RING_RADIUS = 5.0
RING_SENSING = 60.0
PPO_ENVS = 32
PPO_SCENARIO = "search"


def velocity_single(seconds: float) -> dict[str, Any]:
    """Env-steps/s of the PettingZoo parallel env of ``paper_s1`` in velocity mode."""
    env = splitcbf_env.parallel_env(SCENARIO, action_mode="velocity")
    out = _parallel_rate(env, {a: np.zeros(2) for a in env.possible_agents}, seconds)
    return {**out, "max_cycles": env.max_cycles}


def ring_scenario(n: int) -> Scenario:
    """N robots on a ring of circumference ``n * RING_SPACING`` around one task at its centre."""
    ring = n * RING_SPACING / (2.0 * math.pi)
    angles = 2.0 * math.pi * np.arange(n) / n
    robots = tuple(
        Robot((ring * math.cos(a), ring * math.sin(a)), RING_RADIUS, 10.0) for a in angles
    )
    deadline = 2.0 * ring / 10.0 + 10.0
    return Scenario(
        name=f"ring_{n}",
        robots=robots,
        tasks=(Task((0.0, 0.0), 20.0, deadline),),
        sensing=Sensing(range=RING_SENSING),
    )


def ring_scaling(robots: tuple[int, ...], steps: int) -> dict[str, Any]:
    """Median ms per ``BatchedEnv.step`` (after 3 untimed steps) for each robot count (an
    ``unavailable`` record where the env cannot hold its state)."""
    from splitcbf_env.envs.batched import BatchedEnv

    out: dict[str, Any] = {}
    for n in robots:
        env = BatchedEnv(ring_scenario(n), 1, action_mode="velocity")
        try:
            env.reset(seed=0)
        except MemoryError as exc:  # each robot's coverage grid (docs/model.md §9.5): N x G cells
            out[str(n)] = {"robots": n, "unavailable": f"reset: MemoryError: {exc}"}
            continue
        actions = np.zeros((1, n, 2))
        times = []
        for k in range(steps + 3):
            start = time.perf_counter()
            env.step(actions)
            if k >= 3:
                times.append(time.perf_counter() - start)
        out[str(n)] = {"robots": n, "steps": steps, "ms_per_step": median_ms(times)}
    return out


def filter_call(calls: int) -> dict[str, Any]:
    """Median us per ``SafetyFilter`` call on ``paper_s1`` (B = 1) over ``calls`` calls (after 20
    untimed ones), and per bare kernel call (the compiled entry with the last call's arrays)."""
    f = splitcbf_env.SafetyFilter(SCENARIO)
    f.reset()
    x, dt = f.world.x0.copy(), f.world.dt
    u_nom = np.zeros_like(x)
    times = []
    for k in range(calls + 20):
        start = time.perf_counter()
        out = f(x, u_nom, (k + 1) * dt)
        if k >= 20:
            times.append(time.perf_counter() - start)
        x = x + dt * out.u
    compiled = f._compiled
    assert compiled is not None and compiled.last is not None
    args = compiled.last
    entry = compiled.entry.point(args)
    bare = []
    for _ in range(calls):
        start = time.perf_counter()
        entry(*args)
        bare.append(time.perf_counter() - start)
    return {
        "calls": calls,
        "us_per_call": 1e3 * median_ms(times),
        "kernel_us_per_call": 1e3 * median_ms(bare),
    }


def ppo_share(timesteps: int, seed: int = 0) -> dict[str, Any]:
    """Wall time of ``PPO.learn`` and the part of it inside the VecEnv (reset and step_wait)."""
    sb3 = optional_import("stable_baselines3")
    venv = splitcbf_env.make_vec_env(PPO_SCENARIO, PPO_ENVS)
    inside = [0.0]

    def timed(fn: Any) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                inside[0] += time.perf_counter() - start

        return wrapper

    venv.step_wait = timed(venv.step_wait)  # type: ignore[method-assign]
    venv.reset = timed(venv.reset)  # type: ignore[method-assign]
    model = sb3.PPO("MlpPolicy", venv, n_steps=128, batch_size=2048, seed=seed, device="cpu")
    start = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    wall = time.perf_counter() - start
    return {
        "copies": PPO_ENVS,
        "sub_envs": venv.num_envs,
        "timesteps": int(model.num_timesteps),
        "wall_seconds": wall,
        "env_seconds": inside[0],
        "env_share": inside[0] / wall,
    }


_STARTUP = (
    "import time; t0 = time.perf_counter(); import numpy as np; import splitcbf_env; "
    "env = splitcbf_env.BatchedEnv('paper_s1', 1); env.reset(seed=0); "
    "env.step(np.zeros((1, env.n_robots, 2))); print(time.perf_counter() - t0)"
)


def startup(cold: bool = True) -> dict[str, Any]:
    """Seconds from ``import splitcbf_env`` to the first step, with a cold (empty, then filled)
    numba cache and warm; without ``cold``, warm with this process's cache only (cold: None)."""
    if not cold:
        return {"cold_seconds": None, "warm_seconds": _first_step(None)}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        return {"cold_seconds": _first_step(env), "warm_seconds": _first_step(env)}


def _first_step(env: dict[str, str] | None) -> float:
    """Seconds to the first step in a fresh interpreter with the environment ``env``."""
    proc = subprocess.run(
        [sys.executable, "-c", _STARTUP], env=env, capture_output=True, text=True, check=True
    )
    return float(proc.stdout.strip().splitlines()[-1])
