"""Timing helpers, the run sizes and the machine description shared by the measurements."""

from __future__ import annotations

import importlib
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Any

__all__ = [
    "FULL",
    "QUICK",
    "SMOKE",
    "Sizes",
    "Unavailable",
    "machine",
    "max_rss_mb",
    "median_ms",
    "optional_import",
    "rate",
    "repeat_times",
    "set_torch_threads",
]


class Unavailable(Exception):
    """A measurement cannot run here (an optional package or function is missing)."""


def optional_import(*modules: str) -> ModuleType:
    """The first of ``modules`` (one baseline module's names across versions) that exists.

    Raises :class:`Unavailable` with the real reason: "not installed" only when the top-level
    package is missing; any other failure of the import (a broken install, an incompatible
    dependency) as the exception itself; and which names the installed version lacks.
    """
    for name in modules:
        package = name.partition(".")[0]
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == package:
                raise Unavailable(f"{package} is not installed") from None
            if exc.name != name:  # a module that the package itself imports is missing
                raise Unavailable(f"importing {name} failed: {exc!r}") from None
        except Exception as exc:  # noqa: BLE001 - a broken install can raise anything: say what
            raise Unavailable(f"importing {name} failed: {exc!r}") from None
    package = modules[0].partition(".")[0]
    version = _version(package) or "of unknown version"
    raise Unavailable(f"the installed {package} ({version}) has none of {', '.join(modules)}")


@dataclass(frozen=True, slots=True)
class Sizes:
    """Problem sizes of one run.

    Attributes:
        problems: filter QPs assembled from random world states; subset: how many of them the
            qpsolvers backends solve; kernel: batch size for the bare compiled kernel.
        repeats: timing repeats of the batched solvers.
        seconds: wall time of each steps/s measurement.
        vec_envs: numbers of batched envs; robots: robot counts of the scaling sweep.
        scaling_steps: world steps timed per robot count.
        memory_envs, memory_steps: batch size and steps of the memory measurement.
        ring_robots, ring_steps: robot counts and timed steps of the ring scaling (each count
            is compared with the one before it).
        ppo_timesteps: robot-steps of the PPO run (rounded up to whole rollouts by SB3).
        filter_calls: timed ``SafetyFilter`` calls (and bare kernel calls).
        cold_start: also time a start with an empty numba cache (a whole compile, minutes).
    """

    problems: int
    subset: int
    kernel: int
    repeats: int
    seconds: float
    vec_envs: tuple[int, ...]
    robots: tuple[int, ...]
    scaling_steps: int
    memory_envs: int
    memory_steps: int
    ring_robots: tuple[int, ...] = (100, 1000, 10_000)
    ring_steps: int = 20
    ppo_timesteps: int = 3 * 128 * 128
    filter_calls: int = 2000
    cold_start: bool = True


FULL = Sizes(4000, 500, 100_000, 7, 3.0, (1, 64, 1024), (10, 50, 100), 50, 1024, 100)
QUICK = Sizes(200, 50, 10_000, 2, 0.3, (1, 8), (10,), 10, 8, 20, (10, 40), 3, 128 * 128, 200)
# every measurement once on the least work (a rate is its 3 warm-up + 3 timed calls; PPO one
# rollout; no cold start): numbers are meaningless, the run checks that everything runs and is
# recorded
SMOKE = Sizes(20, 5, 100, 1, 0.0, (1, 8), (10,), 1, 2, 2, (10, 40), 1, 1, 3, False)


def repeat_times(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall times in seconds of ``repeats`` calls of ``fn``."""
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def rate(fn: Callable[[], object], seconds: float, warmup: int = 3) -> dict[str, float]:
    """Calls of ``fn`` per second over at least ``seconds`` (after ``warmup`` untimed calls)."""
    for _ in range(warmup):
        fn()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or calls < 3:
        fn()
        calls += 1
    return {"calls": calls, "seconds": elapsed, "per_second": calls / elapsed}


def median_ms(times: list[float]) -> float:
    """Median of wall times in seconds, in milliseconds."""
    return 1e3 * statistics.median(times)


def max_rss_mb() -> float:
    """This process's peak resident set size in MB.

    Linux: ``VmHWM`` of ``/proc/self/status``, since ``getrusage``'s ``ru_maxrss`` survives
    ``exec`` and so reports the parent's peak in a child started by ``subprocess``. Elsewhere:
    ``resource.getrusage`` (KiB on Linux, bytes on macOS).
    """
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 2**10
    import resource

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 2**20 if sys.platform == "darwin" else rss / 2**10


def _cpu_model() -> str | None:
    info = Path("/proc/cpuinfo")
    if not info.is_file():
        return None
    for line in info.read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return None


def set_torch_threads(threads: int) -> int | None:
    """Set torch's intra-op threads if torch is installed; return the setting (None without)."""
    try:
        import torch
    except ImportError:
        return None
    torch.set_num_threads(threads)
    return torch.get_num_threads()


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def machine() -> dict[str, Any]:
    """Processor, core count and the versions of everything that is timed."""
    packages = (
        "numpy",
        "numba",
        "scipy",
        "qpsolvers",
        "osqp",
        "daqp",
        "quadprog",
        "pettingzoo",
        "mpe2",
        "vmas",
        "torch",
        "stable-baselines3",
    )
    return {
        "processor": platform.processor(),
        "cpu_model": _cpu_model(),
        "machine": platform.machine(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "versions": {name: _version(name) for name in packages},
    }
