"""Measurement 5: peak memory of a batched env, in a fresh process so its RSS is the env's own.

``python -m benchmarks.memory {ours,core,vmas} ENVS STEPS [--torch-threads T]`` prints one JSON
line (ours: ``make_vec_env``, which imports torch through SB3; core: the ``BatchedEnv`` alone):
the max RSS after the imports and a one-env, one-step warm-up (which loads ours' compiled
kernels), the max RSS after building ENVS envs, reset and STEPS zero-action steps, and (ours
only; torch's allocator is invisible to it) the ``tracemalloc`` peak of a second build and STEPS
steps, run after the RSS pass so that tracing does not inflate the RSS.
"""

from __future__ import annotations

import argparse
import gc
import json
import subprocess
import sys
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .common import Unavailable, max_rss_mb, set_torch_threads
from .envs import core_batch, ours_batch, vmas_batch

__all__ = ["measure_memory"]

_ROOT = Path(__file__).resolve().parent.parent


def _steps(batch: Callable[[int], tuple[Any, Any]], envs: int, steps: int) -> None:
    env, actions = batch(envs)
    for _ in range(steps):
        env.step(actions)


def _measure(which: str, envs: int, steps: int) -> dict[str, Any]:
    batch = {"ours": ours_batch, "core": core_batch, "vmas": vmas_batch}[which]
    _steps(batch, 1, 1)
    warm = max_rss_mb()
    _steps(batch, envs, steps)
    peak = max_rss_mb()
    out = {
        "envs": envs,
        "steps": steps,
        "warmup_rss_mb": warm,
        "max_rss_mb": peak,
        "rss_above_warmup_mb": peak - warm,
    }
    if which != "vmas":
        gc.collect()
        tracemalloc.start()
        _steps(batch, envs, steps)
        out["tracemalloc_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
        tracemalloc.stop()
    return out


def measure_memory(which: str, envs: int, steps: int, torch_threads: int) -> dict[str, Any]:
    """Run this module in a fresh interpreter and return its JSON line."""
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.memory",
        which,
        str(envs),
        str(steps),
        "--torch-threads",
        str(torch_threads),
    ]
    proc = subprocess.run(cmd, cwd=_ROOT, capture_output=True, text=True, check=False)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-500:]}")
    return json.loads(lines[-1])


def main() -> None:
    """Command-line entry point (see module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("which", choices=("ours", "core", "vmas"))
    parser.add_argument("envs", type=int)
    parser.add_argument("steps", type=int)
    parser.add_argument("--torch-threads", type=int, default=1)
    args = parser.parse_args()
    if args.which != "core":  # the batched env alone imports no torch: keep it out
        set_torch_threads(args.torch_threads)
    try:
        out = _measure(args.which, args.envs, args.steps)
    except Unavailable as exc:
        out = {"unavailable": str(exc)}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
