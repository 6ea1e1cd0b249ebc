"""Per-robot info dicts, shared by the PettingZoo env and the vectorized env (fresh objects)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.nominal import coverage_gradient
from ..core.world import World, WorldState
from ..engine import StepOutput
from ..safety.problem import STATUS_NAMES
from ..types import BoolArray, FloatArray

__all__ = ["robot_infos"]


def robot_infos(
    world: World,
    state: WorldState,
    last: dict[str, Any],
    u_ref: FloatArray,
    clipped: BoolArray,
    envs: range,
) -> list[dict[str, Any]]:
    """Infos of every robot of the environments ``envs``, in order (env-major).

    Args:
        world, state: the world and its (batched) state after the step.
        last: ``u`` ``(B, N, 2)``, ``h`` ``(B, M, N)``, ``warning`` ``(B, M)`` and ``out`` (the
            step's :class:`StepOutput`, absent after ``reset``).
        u_ref: reference velocities ``(B, N, 2)``; clipped: clipped actions ``(B, N)``.
        envs: which environments of the batch to report.
    """
    n = world.n_robots
    out: StepOutput | None = last.get("out")
    grad = coverage_gradient(world, state)
    if out is None:
        status = np.zeros(state.x.shape[0] * n, dtype=np.int64)
        slack = np.zeros_like(status, dtype=np.float64)
        collision = np.zeros(state.x.shape[:2], dtype=bool)
    else:
        status, slack = out.result.status, out.result.max_slack()
        collision = out.events.robot_collision | out.events.obstacle_collision
    infos = []
    for b in envs:
        for i in range(n):
            p = b * n + i
            infos.append(
                {
                    "tasks_satisfied": state.satisfied[b].copy(),
                    "deadline_missed": state.missed[b].copy(),
                    "deadline_warning": last["warning"][b].copy(),
                    "alpha": state.alpha[b, :, i].copy(),
                    "h": last["h"][b, :, i].copy(),
                    "u_nominal": np.array(u_ref[b, i], dtype=np.float64),
                    "u_safe": np.array(last["u"][b, i], dtype=np.float64),
                    "filter_status": STATUS_NAMES[int(status[p])],
                    "slack": float(slack[p]),
                    "relaxed": [] if out is None else out.result.relaxed_rows(p),
                    "collision": bool(collision[b, i]),
                    "action_clipped": bool(clipped[b, i]),
                    "coverage_grad": grad[b, i].copy(),
                    "targets_detected": int(np.sum(state.detected[b])),
                }
            )
    return infos
