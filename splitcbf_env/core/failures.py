"""Random robot failures for training and evaluation (docs/model.md §9.1).

A scenario's ``[[failures]]`` and random failures use one mechanism: per-robot failure times
``fail_at`` (s, inf = never) in the world state; a robot is failed from the first step with
t >= fail_at. An environment draws random times at reset from its seeded generator and combines
them with the scenario's by ``np.minimum`` before :func:`~splitcbf_env.core.world.initial_state`.
"""

from __future__ import annotations

import math

import numpy as np

from ..types import FloatArray

__all__ = ["draw_failure_times"]


def draw_failure_times(
    rng: np.random.Generator, n_robots: int, rate: float, horizon: float
) -> FloatArray:
    """Exponential failure times ``(N,)`` with ``rate`` failures per robot per second.

    Each robot's time is drawn independently (memoryless failures at a constant rate); a time
    after ``horizon`` becomes inf (the robot does not fail in the episode). ``rate = 0`` draws
    nothing from ``rng`` and returns inf for every robot, so an env without failures consumes no
    random numbers for them.
    """
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not math.isfinite(rate):
        raise ValueError(f"failure_rate must be a finite number, got {rate!r}")
    if rate < 0.0:
        raise ValueError(f"failure_rate must be >= 0, got {rate!r}")
    if rate == 0.0:
        return np.full(n_robots, np.inf)
    times = rng.exponential(1.0 / rate, size=n_robots)
    return np.where(times <= horizon, times, np.inf)
