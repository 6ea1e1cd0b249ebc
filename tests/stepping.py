"""One compiled env step for reference velocities, for tests that drive the world directly."""

from functools import cache

import numpy as np

from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.fused.step import FusedStep


@cache
def fused(world, backend):
    """The env's compiled step of ``world`` in velocity mode (built once per world and backend)."""
    return FusedStep(
        world,
        backend=backend,
        velocity_mode=True,
        observation=ObservationConfig(),
        reward=RewardConfig(),
    )


def step(world, state, u_ref, backend="exact"):
    """The env's step (velocity mode) for references ``u_ref`` ``(B, N, 2)`` in speed units,
    each component clipped to +-v_max as the env clips actions: the new state and the
    compiled step's outputs (:class:`~splitcbf_env.fused.layout.Step`)."""
    action = np.clip(np.asarray(u_ref, dtype=np.float64) / world.v_max[None, :, None], -1.0, 1.0)
    return fused(world, backend)(state, action)
