"""Run every benchmark side by side with its baseline; print a table and write JSON.

``python -m benchmarks.run [--quick | --smoke] [--out PATH] [--seed S] [--torch-threads T]``

Ratios are "times better than the baseline" (> 1: ours is faster or smaller). Speed is measured
here and never asserted by the tests. A measurement whose optional package (mpe2, vmas, daqp,
quadprog) or function is missing is recorded as ``{"unavailable": reason}``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from .common import FULL, QUICK, SMOKE, Sizes, Unavailable, machine, set_torch_threads
from .envs import (
    core_batch,
    mpe2_single,
    ours_batch,
    ours_single,
    vec_rate,
    vmas_batch,
)
from .memory import measure_memory
from .qp import QP_SOLVERS, measure_qp
from .scaling import BASELINE_SOLVERS, measure_scaling
from .targets import PPO_ENVS, filter_call, ppo_share, ring_scaling, startup, velocity_single

__all__ = ["Row", "main", "run", "table"]

DEFAULT_OUT = Path(__file__).resolve().parent / "results.json"
SPEEDUP_TARGET = 500.0  # solve_exact against OSQP
ACCURACY_TARGET = 1e-6  # |u_exact - u_reference| / v_max
STEP_TARGET_MS = 5.0  # one filtered world step at N = 100
STEP_TARGET_N = 100
VELOCITY_TARGET = 3.0  # single env, velocity mode, against MPE2
VEC_TARGET = 4.0  # make_vec_env B=1024 against VMAS
PPO_SHARE_TARGET = 0.15  # share of PPO's wall time inside the VecEnv
RING_TARGET = 12.0  # cost per step at 10x the robots (N=1000 over N=100, N=10000 over N=1000)
RING_LARGE_N = 10_000
RING_LARGE_MS = 25.0  # ms per env step of the ring with RING_LARGE_N robots
FILTER_CALL_US = 20.0  # us per SafetyFilter call, paper_s1, B = 1
NOTES = {
    "qp": "solve_exact on the whole batch (median of repeats / P); the qpsolvers backend "
    "(solve_qpsolvers, its defaults: OSQP eps 1e-9 + polishing) once on the first `subset` "
    "problems, one QP per problem with the disc as a 128-gon; the kernel is "
    "exact.project alone on normalised rows tiled to `kernel` problems. |du| is the Euclidean "
    "distance divided by v_max.",
    "single_env": "zero actions, reset when env.agents is empty; MPE2 gets max_cycles equal to "
    "ours so both reset equally often.",
    "vec_env": "ours (make_vec_env, the SB3 adapter) auto-resets ended copies; core is the "
    "BatchedEnv itself (the compiled step); "
    "VMAS navigation (no max_steps) never ends. env-steps/s = envs x steps / s.",
    "scaling": "same positions and reference velocities for both at every step; ours is the "
    "env's compiled step (rows, filter, integration, events, alpha update), the baseline "
    "assembles and solves one QP over 2N velocities with all N(N-1)/2 pair rows, a box "
    "|u_k| <= v_max, d_s = 30, gamma = the scenario's class-K gain, solver defaults through "
    "qpsolvers (OSQP eps 1e-3, no polishing: looser than ours).",
    "memory": "each side in a fresh process that imports only what it measures; RSS is VmHWM "
    "(Linux); ours (make_vec_env) imports torch through stable-baselines3, as VMAS does; core "
    "(the BatchedEnv alone) imports no torch.",
    "targets": "velocity: parallel_env paper_s1 action_mode=velocity, zero actions; ppo: SB3 "
    "PPO n_steps=128 batch_size=2048 on make_vec_env('search', 32), share of learn() inside "
    "reset/step_wait; ring: BatchedEnv B=1 velocity mode (the compiled step at every N), "
    "robots 30 apart on a ring around one task, sensing 60, full env step; filter: "
    "SafetyFilter('paper_s1') B=1, exact backend, zero nominal, robots moved by its answer, t + dt "
    "per call (median), and the compiled kernel of the same call alone; startup: fresh process, "
    "import to first step, empty NUMBA_CACHE_DIR then the same directory again.",
}


def _try(fn: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any]:
    try:
        return fn(*args)
    except Unavailable as exc:
        return {"unavailable": str(exc)}


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run(sizes: Sizes, seed: int, torch_threads: int) -> dict[str, Any]:
    """All measurements, in one process (memory in fresh subprocesses)."""
    threads = set_torch_threads(torch_threads)
    out: dict[str, Any] = {
        "command": shlex.join(sys.orig_argv),
        "machine": machine(),
        "threads": {
            "torch_num_threads": threads,
            "numba": "serial kernels (no parallel=True): one core",
            "numba_num_threads": getattr(numba.config, "NUMBA_NUM_THREADS", None),
            "env": {
                v: os.environ.get(v)
                for v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
            },
        },
        "sizes": asdict(sizes),
        "seed": seed,
        "notes": NOTES,
    }
    start = time.perf_counter()
    _log("1/6 filter QPs")
    out["qp"] = measure_qp(sizes, np.random.default_rng(seed))
    _log("2/6 single env")
    ours = ours_single(sizes.seconds)
    out["single_env"] = {"ours": ours, "mpe2": _try(mpe2_single, sizes.seconds, ours["max_cycles"])}
    _log("3/6 vectorized envs")
    out["vec_env"] = {
        str(b): {
            "ours": _try(vec_rate, ours_batch, b, sizes.seconds),
            "core": _try(vec_rate, core_batch, b, sizes.seconds),
            "vmas": _try(vec_rate, vmas_batch, b, sizes.seconds),
        }
        for b in sizes.vec_envs
    }
    _log("4/6 scaling in robots")
    out["scaling"] = {str(n): measure_scaling(n, sizes.scaling_steps) for n in sizes.robots}
    _log("5/6 memory")
    b, steps = sizes.memory_envs, sizes.memory_steps
    out["memory"] = {
        w: measure_memory(w, b, steps, torch_threads) for w in ("ours", "core", "vmas")
    }
    _log("6/6 targets: velocity mode, PPO share, ring scaling, start-up")
    out["targets"] = {
        "velocity_single": velocity_single(sizes.seconds),
        "ppo": _try(ppo_share, sizes.ppo_timesteps, seed),
        "ring": ring_scaling(sizes.ring_robots, sizes.ring_steps),
        "filter": filter_call(sizes.filter_calls),
        "startup": startup(sizes.cold_start),
    }
    out["wall_seconds"] = time.perf_counter() - start
    out["table"] = [asdict(row) for row in table(out)]
    return out


@dataclass(frozen=True, slots=True)
class Row:
    """One line of the printed table."""

    measurement: str
    ours: str
    baseline: str
    ratio: str
    target: str
    met: bool | None


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def _cell(x: float | dict[str, Any] | None) -> str:
    return "unavailable" if isinstance(x, dict) else _num(x)


def _row(
    name: str, ours: Any, base: Any, better: str, target: str = "", met: bool | None = None
) -> Row:
    """A row comparing two numbers (or ``None`` or an unavailable record).

    ``better`` is ``"lower"`` for times and memory, ``"higher"`` for rates.
    """
    ratio = "-"
    if all(isinstance(x, int | float) and x > 0 for x in (ours, base)):
        ratio = f"{base / ours if better == 'lower' else ours / base:.3g}x"
    return Row(name, _cell(ours), _cell(base), ratio, target, met)


def _value(section: dict[str, Any], key: str) -> Any:
    """``section[key]``, or ``section`` itself (the unavailable record) when it is missing."""
    return section.get(key, section)


def _qp_rows(qp: dict[str, Any]) -> list[Row]:
    exact = qp["exact"]["us_per_qp"]
    sub = qp["subset"]["problems"]
    rows = []
    for solver in QP_SOLVERS:
        us = _value(qp["qpsolvers"][solver], "us_per_qp")
        target, met = "", None
        if solver == "osqp" and not isinstance(us, dict):
            target, met = f">= {SPEEDUP_TARGET:g}x", us / exact >= SPEEDUP_TARGET
        rows.append(
            _row(
                f"QP us/QP: solve_exact (P={qp['problems']}) vs {solver} (P={sub})",
                exact,
                us,
                "lower",
                target,
                met,
            )
        )
    osqp = _value(qp["qpsolvers"]["osqp"], "us_per_qp")
    rows.append(
        _row(
            f"QP us/QP: bare project kernel (P={qp['kernel']['problems']}) vs osqp",
            qp["kernel"]["us_per_qp"],
            osqp,
            "lower",
        )
    )
    ref = qp["reference"]
    if "unavailable" in ref:
        rows.append(
            Row(
                "QP |du|/v_max vs tight reference",
                "unavailable",
                "-",
                "-",
                f"<= {ACCURACY_TARGET:g}",
                None,
            )
        )
    else:
        diff = ref["max_diff"]
        rows.append(
            Row(
                f"QP |du|/v_max vs tight reference ({ref['solver']} + tangent cuts, "
                f"{ref['compared']} ok)",
                _num(diff),
                "-",
                "-",
                f"<= {ACCURACY_TARGET:g}",
                diff is not None and diff <= ACCURACY_TARGET,
            )
        )
    bound = qp["polygon_bound"]
    for solver in QP_SOLVERS:
        other = qp["qpsolvers"][solver]
        if "unavailable" in other:
            continue
        diff = other["max_diff_ok"]
        rows.append(
            Row(
                f"QP |du|/v_max vs {solver}, both ok ({other['both_ok']})",
                _num(diff),
                "-",
                "-",
                f"<= {bound:.3g} (128-gon)",
                diff is not None and diff <= bound,
            )
        )
        rows.append(
            Row(
                f"QP |du|/v_max vs {solver}, disc inactive ({qp['subset']['exact_ok_interior']})",
                _num(other["max_diff_interior"]),
                "-",
                "-",
                "",
                None,
            )
        )
    return rows


def _velocity_row(ours: dict[str, Any], mpe2: dict[str, Any]) -> Row:
    base = _value(mpe2, "per_second")
    target, met = "", None
    if isinstance(base, float):
        target, met = f">= {VELOCITY_TARGET:g}x", ours["per_second"] / base >= VELOCITY_TARGET
    return _row(
        "env-steps/s: parallel_env paper_s1 velocity mode vs MPE2 simple_spread N=5",
        ours["per_second"],
        base,
        "higher",
        target,
        met,
    )


def _target_rows(targets: dict[str, Any]) -> list[Row]:
    """PPO's share inside the VecEnv, the ring's cost ratio and the start-up times."""
    rows = []
    ppo = targets["ppo"]
    share = _value(ppo, "env_share")
    rows.append(
        Row(
            f"PPO on make_vec_env('search', {PPO_ENVS}): share of wall time in the VecEnv",
            _cell(share),
            "-",
            "-",
            f"<= {PPO_SHARE_TARGET:g}",
            None if isinstance(share, dict) else share <= PPO_SHARE_TARGET,
        )
    )
    ring = targets["ring"]
    sizes = sorted(ring, key=int)
    for a, b in itertools.pairwise(sizes):
        small, large = ring[a], ring[b]
        measured = "unavailable" not in small and "unavailable" not in large
        ratio = large["ms_per_step"] / small["ms_per_step"] if measured else None
        rows.append(
            Row(
                f"ms/step ring N={large['robots']} vs N={small['robots']} (BatchedEnv, sensing 60)",
                _cell(_value(large, "ms_per_step")),
                _cell(_value(small, "ms_per_step")),
                "-" if ratio is None else f"{ratio:.3g}x slower",
                f"<= {RING_TARGET:g}x",
                None if ratio is None else ratio <= RING_TARGET,
            )
        )
    largest = ring[sizes[-1]]
    at_target = largest["robots"] == RING_LARGE_N
    ms = _value(largest, "ms_per_step")
    rows.append(
        Row(
            f"ms/step ring N={largest['robots']} (BatchedEnv, sensing 60)",
            _cell(ms),
            "-",
            "-",
            f"<= {RING_LARGE_MS:g} ms" if at_target else "",
            ms <= RING_LARGE_MS if at_target and not isinstance(ms, dict) else None,
        )
    )
    call = targets["filter"]
    rows.append(
        Row(
            "us per SafetyFilter call, paper_s1, B=1 (bare compiled kernel as baseline)",
            _num(call["us_per_call"]),
            _num(call["kernel_us_per_call"]),
            f"{call['us_per_call'] / call['kernel_us_per_call']:.3g}x the kernel",
            f"<= {FILTER_CALL_US:g} us",
            call["us_per_call"] <= FILTER_CALL_US,
        )
    )
    boot = targets["startup"]
    rows.append(
        _row(
            "s from import to first step: warm vs cold numba cache",
            boot["warm_seconds"],
            boot["cold_seconds"],
            "lower",
        )
    )
    return rows


def table(out: dict[str, Any]) -> list[Row]:
    """The summary rows of a results dict."""
    rows = _qp_rows(out["qp"])
    single = out["single_env"]
    rows.append(
        _row(
            "env-steps/s: parallel_env paper_s1 vs MPE2 simple_spread N=5",
            single["ours"]["per_second"],
            _value(single["mpe2"], "per_second"),
            "higher",
        )
    )
    rows.append(_velocity_row(out["targets"]["velocity_single"], single["mpe2"]))
    for b, pair in out["vec_env"].items():
        ours, vmas = (_value(pair[k], "env_steps_per_second") for k in ("ours", "vmas"))
        target, met = "", None
        if b == "1024" and all(isinstance(x, float) for x in (ours, vmas)):
            target, met = f">= {VEC_TARGET:g}x", ours / vmas >= VEC_TARGET
        rows.append(
            _row(
                f"env-steps/s: make_vec_env B={b} vs VMAS navigation",
                ours,
                vmas,
                "higher",
                target,
                met,
            )
        )
        core = _value(pair.get("core", {"unavailable": "not run"}), "env_steps_per_second")
        rows.append(_row(f"env-steps/s: BatchedEnv B={b} vs VMAS", core, vmas, "higher"))
    for n, res in out["scaling"].items():
        for solver in BASELINE_SOLVERS:
            base = res["baseline_ms"].get(solver, {"unavailable": solver})
            target, met = "", None
            if int(n) == STEP_TARGET_N and solver == BASELINE_SOLVERS[0]:
                target, met = f"< {STEP_TARGET_MS:g} ms", res["ours_ms"] < STEP_TARGET_MS
            rows.append(
                _row(
                    f"ms/step N={n}: env step vs Robotarium cert. ({solver})",
                    res["ours_ms"],
                    base,
                    "lower",
                    target,
                    met,
                )
            )
    rows.extend(_target_rows(out["targets"]))
    mem = out["memory"]
    b = out["sizes"]["memory_envs"]
    for key, label in (("max_rss_mb", "max RSS"), ("rss_above_warmup_mb", "RSS above warm-up")):
        rows.append(
            _row(
                f"MB {label}: make_vec_env B={b} vs VMAS",
                _value(mem["ours"], key),
                _value(mem["vmas"], key),
                "lower",
            )
        )
    core_mb, vmas_mb = (_value(mem[k], "max_rss_mb") for k in ("core", "vmas"))
    measured = isinstance(core_mb, float) and isinstance(vmas_mb, float)
    rows.append(
        _row(
            f"MB max RSS: BatchedEnv B={b} (no torch) vs VMAS",
            core_mb,
            vmas_mb,
            "lower",
            "<= VMAS",
            core_mb <= vmas_mb if measured else None,
        )
    )
    rows.append(
        _row(
            f"MB tracemalloc peak: make_vec_env B={b}, build + steps",
            _value(mem["ours"], "tracemalloc_peak_mb"),
            None,
            "lower",
        )
    )
    return rows


def render(rows: list[Row]) -> str:
    """The rows as an aligned text table."""
    head = ("measurement", "ours", "baseline", "ratio", "target", "met?")
    cells = [head] + [
        (
            r.measurement,
            r.ours,
            r.baseline,
            r.ratio,
            r.target,
            "" if r.met is None else ("yes" if r.met else "NO"),
        )
        for r in rows
    ]
    widths = [max(len(c[i]) for c in cells) for i in range(len(head))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(cell, widths, strict=True)).rstrip() for cell in cells
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point (see module docstring)."""
    parser = argparse.ArgumentParser(description="splitcbf-env benchmarks against baselines")
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="small sizes")
    size.add_argument("--smoke", action="store_true", help="least work: checks that all runs")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON output path")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch intra-op threads (VMAS; ours runs on one core)",
    )
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else SMOKE if args.smoke else FULL
    out = run(sizes, args.seed, args.torch_threads)
    print(render(table(out)))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    print(f"\nwrote {args.out} ({out['wall_seconds']:.0f} s)")


if __name__ == "__main__":
    main()
