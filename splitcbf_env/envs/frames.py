"""One copy of a batched env drawn as an RGB frame, shared by the PettingZoo and SB3 adapters."""

from __future__ import annotations

import numpy as np

from ..render import Renderer
from .batched import BatchedEnv

__all__ = ["copy_frame"]


def copy_frame(renderer: Renderer, core: BatchedEnv, e: int) -> np.ndarray:
    """Copy ``e`` of ``core`` now, as an ``(H, W, 3)`` uint8 frame (no arrows right after a reset)."""
    last = core.last
    if last is None:
        raise RuntimeError("render() called before reset(): call env.reset() first")
    st = last.state
    info = last.info if st.k[e] > 0 else None
    return renderer.frame(
        float(st.t[e]),
        st.x[e],
        st.alpha[e],
        st.satisfied[e],
        st.detected[e],
        np.zeros((core.n_robots, 2)) if info is None else info["u_safe"][e],
        None if info is None else np.where(st.failed[e, :, None], 0.0, info["u_nominal"][e]),
        missed=st.missed[e],
        satisfied_at=st.satisfied_at[e],
        heading=st.heading[e],
        failed=st.failed[e],
        targets=st.targets[e],
    )
