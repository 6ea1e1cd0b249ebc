"""Numeric, fixed-shape infos of the batched environment: every value is ``(B, N, ...)``.

Keys (the same from ``reset`` on; team-level values are repeated for every robot):

| key | shape | meaning |
|---|---|---|
| ``tasks_satisfied``, ``deadline_missed``, ``deadline_warning`` | (M,) bool | task outcomes; warning: no robot can still make it |
| ``alpha``, ``h`` | (M,) float | the robot's coefficient and eq. 6 value |
| ``u_nominal``, ``u_safe`` | (2,) float | reference and filtered velocity (physical units) |
| ``filter_status`` | int | a :class:`~splitcbf_env.safety.problem.FilterStatus` code |
| ``slack`` | float | largest row slack (speed units) |
| ``relaxed`` | (len(RowKind),) bool | which row kinds were relaxed, indexed by ``RowKind`` |
| ``deadline_relaxed`` | (M,) bool | which tasks' deadline rows were relaxed |
| ``collision``, ``action_clipped`` | bool | contact this step; the action was outside [-1, 1] |
| ``coverage_grad`` | (2,) float | dH/dx over the robot's sensed, undetected targets |
| ``targets_detected`` | int | team total so far |
| ``failed`` | bool | the robot has failed: it stands still for the rest of the episode |
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..core.world import WorldState
from ..fused.layout import Step
from ..safety.problem import FilterStatus, RowKind
from ..types import BoolArray, FloatArray

__all__ = ["INFO_KEYS", "fused_infos", "reset_infos", "robot_dicts"]

INFO_KEYS = (
    "tasks_satisfied",
    "deadline_missed",
    "deadline_warning",
    "alpha",
    "h",
    "u_nominal",
    "u_safe",
    "filter_status",
    "slack",
    "relaxed",
    "deadline_relaxed",
    "collision",
    "action_clipped",
    "coverage_grad",
    "targets_detected",
    "failed",
)


def _per_robot(team: np.ndarray, n: int) -> np.ndarray:
    """A ``(B, ...)`` team value repeated for every robot: ``(B, N, ...)``."""
    return np.repeat(team[:, None], n, axis=1)


def reset_infos(state: WorldState, coverage_grad: FloatArray) -> dict[str, np.ndarray]:
    """The infos after a reset: the state's values and dH/dx ``(B, N, 2)``, no filter data yet."""
    batch, n = state.x.shape[:2]
    m = state.satisfied.shape[1]
    return _infos(
        state,
        np.zeros((batch, n, 2)),
        np.zeros((batch, n, 2)),
        np.full((batch, n), int(FilterStatus.OK)),
        np.zeros((batch, n)),
        np.zeros((batch, n, len(RowKind)), dtype=bool),
        np.zeros((batch, n, m), dtype=bool),
        np.zeros((batch, n), dtype=bool),
        np.zeros((batch, n), dtype=bool),
        coverage_grad,
    )


def fused_infos(state: WorldState, out: Step, clipped: BoolArray) -> dict[str, np.ndarray]:
    """The infos after a step (the compiled step's outputs, :mod:`splitcbf_env.fused`)."""
    return _infos(
        state,
        out.u_ref,
        out.u,
        out.status,
        out.slack,
        out.relaxed,
        out.deadline_relaxed,
        out.collision,
        clipped,
        out.coverage_grad,
    )


def _infos(
    state: WorldState,
    u_ref: FloatArray,
    u: FloatArray,
    status: np.ndarray,
    slack: FloatArray,
    relaxed: BoolArray,
    deadline_relaxed: BoolArray,
    collision: BoolArray,
    clipped: BoolArray,
    coverage_grad: FloatArray,
) -> dict[str, np.ndarray]:
    n = state.x.shape[1]
    return {
        "tasks_satisfied": _per_robot(state.satisfied, n),
        "deadline_missed": _per_robot(state.missed, n),
        "deadline_warning": _per_robot(state.warning, n),
        "alpha": np.swapaxes(state.alpha, 1, 2).copy(),
        "h": np.swapaxes(state.h, 1, 2).copy(),
        "u_nominal": np.array(u_ref, dtype=np.float64),
        "u_safe": np.array(u, dtype=np.float64),
        "filter_status": status.astype(np.int64),
        "slack": slack,
        "relaxed": relaxed,
        "deadline_relaxed": deadline_relaxed,
        "collision": collision,
        "action_clipped": np.array(clipped, dtype=bool),
        "coverage_grad": coverage_grad,
        "targets_detected": _per_robot(np.sum(state.detected, axis=-1), n).astype(np.int64),
        "failed": state.failed.copy(),
    }


def robot_dicts(info: Mapping[str, np.ndarray]) -> list[dict[str, object]]:
    """Per-robot info dicts, copy-major (``e * N + i``): scalars as Python numbers, fresh arrays.

    Each array value is a row of a fresh copy, so no two dicts (and not the env) share memory.
    """
    batch, n = info["slack"].shape
    flat = {k: v.reshape(batch * n, *v.shape[2:]) for k, v in info.items()}
    columns = {k: v.tolist() if v.ndim == 1 else list(v.copy()) for k, v in flat.items()}
    return [{k: col[j] for k, col in columns.items()} for j in range(batch * n)]
