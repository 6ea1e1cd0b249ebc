"""Measurement 1: per-robot filter QP time and accuracy, the exact solver against qpsolvers.

Problems are the compiled filter's rows (``FusedStep.filter(..., full=True)``) at random world
states of the built-in scenarios: starts perturbed as the env's ``randomize`` does, times drawn so that some robot can still make every deadline, the
splitting coefficients re-split by eq. 11 among the robots that can (as the hand-over protocol
keeps them), and random reference velocities of magnitude up to 2 v_max.
"""

from __future__ import annotations

import statistics
import time
import warnings
from dataclasses import fields, replace
from typing import Any

import numpy as np
import qpsolvers

from splitcbf_env.config import load_scenario
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.splitting import init_alpha
from splitcbf_env.core.starts import random_start
from splitcbf_env.core.world import World, WorldState, initial_state
from splitcbf_env.fused.step import FusedStep
from splitcbf_env.safety.exact import normalise_rows, project, solve_exact
from splitcbf_env.safety.problem import FilterProblem, FilterStatus
from splitcbf_env.safety.qp_backend import POLYGON_BOUND, solve_qpsolvers
from splitcbf_env.types import FloatArray, IntArray

from .common import Sizes, Unavailable, optional_import, repeat_times

__all__ = ["measure_qp", "realistic_problems", "tight_reference"]

SCENARIOS = ("paper_s1", "paper_s2", "multi_task")
PERTURBATION = 60.0  # start perturbation radius, scenario length units
INTERIOR = 0.999  # |u| < INTERIOR v_max: the speed disc is inactive at the exact solution
QP_SOLVERS = ("osqp", "daqp", "quadprog")
REFERENCE_SOLVERS = ("quadprog", "daqp")  # active-set solvers, exact on a polygon
_START_SIDES = 32
_CUT_TOL = 1e-14
_MAX_CUTS = 60


def _states(world: World, batch: int, rng: np.random.Generator) -> WorldState:
    x = np.stack([random_start(world, rng, PERTURBATION) for _ in range(batch)])
    lead = world.scenario.deadline_margin + world.dt
    h0, _ = world.deadline_h(x, np.zeros(batch))
    room = np.maximum(np.min(np.max(h0, axis=-1), axis=-1) - lead, 0.0)  # h falls 1 per second
    k = np.floor(rng.uniform(0.0, 1.0, batch) * room / world.dt).astype(np.int64)
    h, _ = world.deadline_h(x, k * world.dt)
    return replace(initial_state(world, x, k * world.dt), k=k, alpha=init_alpha(h - lead))


def _take(problem: FilterProblem, index: IntArray) -> FilterProblem:
    return FilterProblem(**{f.name: getattr(problem, f.name)[index] for f in fields(problem)})


def _concat(parts: list[FilterProblem]) -> FilterProblem:
    """One batch; rows padded with unused slots to the widest part."""
    rows = max(p.b.shape[1] for p in parts)
    fill = {"G": 0.0, "b": 0.0, "valid": False, "kind": 0, "index": 0, "weight": 1.0, "level": 0}

    def pad(name: str, a: np.ndarray) -> np.ndarray:
        if name not in fill:
            return a
        width = [(0, 0), (0, rows - a.shape[1])] + [(0, 0)] * (a.ndim - 2)
        return np.pad(a, width, constant_values=fill[name])

    names = [f.name for f in fields(FilterProblem)]
    return FilterProblem(
        **{n: np.concatenate([pad(n, getattr(p, n)) for p in parts]) for n in names}
    )


def realistic_problems(count: int, rng: np.random.Generator) -> FilterProblem:
    """``count`` filter problems from random states of the built-in scenarios, shuffled."""
    parts = []
    for name in SCENARIOS:
        world = World.from_scenario(load_scenario(name))
        n = world.n_robots
        batch = -(-count // (len(SCENARIOS) * n))
        angle = rng.uniform(0.0, 2.0 * np.pi, (batch, n))
        speed = rng.uniform(0.0, 2.0, (batch, n)) * world.v_max
        u_ref = speed[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        step = FusedStep(
            world, velocity_mode=True, observation=ObservationConfig(), reward=RewardConfig()
        )
        parts.append(step.filter(_states(world, batch, rng), u_ref, full=True).problem)
    problem = _concat(parts)
    return _take(problem, rng.permutation(problem.size)[:count])


def _reference_one(
    u_ref: FloatArray, G: FloatArray, b: FloatArray, v: float, solver: str
) -> tuple[FloatArray, int]:
    """min |u - u_ref|^2 s.t. G u <= b, |u| <= v: tangent cuts added until |u| <= v (1 + tol)."""
    angle = 2.0 * np.pi * np.arange(_START_SIDES) / _START_SIDES
    cuts = np.stack([np.cos(angle), np.sin(angle)], axis=-1)  # unit normals: n^T u <= v
    for added in range(_MAX_CUTS + 1):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            u = qpsolvers.solve_qp(
                2.0 * np.eye(2),
                -2.0 * u_ref,
                np.vstack([G, cuts]),
                np.concatenate([b, np.full(len(cuts), v)]),
                solver=solver,
            )
        if u is None:
            return np.full(2, np.nan), added
        norm = float(np.linalg.norm(u))
        if norm <= v * (1.0 + _CUT_TOL):
            break
        cuts = np.vstack([cuts, u / norm])
    return np.asarray(u, dtype=np.float64), added


def tight_reference(problem: FilterProblem, solve: np.ndarray, solver: str) -> dict[str, Any]:
    """Independent solutions of the problems where ``solve`` is set (NaN elsewhere).

    Every valid row is used as assembled (not normalised); the disc starts as a circumscribed
    32-gon and is refined by tangent cuts at the solution's direction.
    """
    u = np.full((problem.size, 2), np.nan)
    cuts = []
    for p in np.flatnonzero(solve):
        rows = problem.valid[p]
        v = float(problem.v_max[p])
        u[p], added = _reference_one(
            problem.u_ref[p], problem.G[p, rows], problem.b[p, rows], v, solver
        )
        cuts.append(added)
    excess = np.linalg.norm(u, axis=-1) / problem.v_max - 1.0
    return {
        "u": u,
        "max_cuts": max(cuts, default=0),
        "max_radial_excess": float(np.nanmax(excess, initial=-np.inf)),
        "failed": int(np.sum(solve & np.isnan(u[:, 0]))),
    }


def _counts(status: np.ndarray) -> dict[str, int]:
    return {code.label: int(np.sum(status == code)) for code in FilterStatus}


def _max(values: FloatArray, mask: np.ndarray) -> float | None:
    return float(np.max(values[mask])) if np.any(mask) else None


def _missing_solver(solver: str) -> str:
    """Why qpsolvers lacks ``solver`` (its module is named like it): missing, or how it broke."""
    try:
        optional_import(solver)
    except Unavailable as exc:
        return str(exc)
    return f"{solver} imports, but qpsolvers {qpsolvers.__version__} does not list it"


def measure_qp(sizes: Sizes, rng: np.random.Generator) -> dict[str, Any]:
    """Time ``solve_exact``, the bare kernel and the qpsolvers backends; compare solutions."""
    problem = realistic_problems(sizes.problems, rng)
    size = problem.size
    exact = solve_exact(problem)
    times = repeat_times(lambda: solve_exact(problem), sizes.repeats)
    exact_us = 1e6 * statistics.median(times) / size

    g, b, _, _ = normalise_rows(problem)
    tiles = -(-sizes.kernel // size)
    big = [
        np.tile(a, (tiles,) + (1,) * (a.ndim - 1))[: sizes.kernel]
        for a in (problem.u_ref, g, b, problem.v_max)
    ]
    project(*big)
    kernel_times = repeat_times(lambda: project(*big), sizes.repeats)

    sub = _take(problem, np.arange(min(sizes.subset, size)))
    u_exact = exact.u[: sub.size]
    ok_exact = exact.status[: sub.size] == FilterStatus.OK
    interior = ok_exact & (np.linalg.norm(u_exact, axis=-1) < INTERIOR * sub.v_max)
    out: dict[str, Any] = {
        "problems": size,
        "rows": {
            "slots": int(problem.b.shape[1]),
            "mean_valid": float(np.mean(np.sum(problem.valid, axis=-1))),
        },
        "exact": {
            "us_per_qp": exact_us,
            "us_per_qp_best": 1e6 * min(times) / size,
            "repeats": sizes.repeats,
            "status_counts": _counts(exact.status),
            "interior_fraction": float(
                np.mean(np.linalg.norm(exact.u, axis=-1) < INTERIOR * problem.v_max)
            ),
        },
        "kernel": {
            "us_per_qp": 1e6 * statistics.median(kernel_times) / sizes.kernel,
            "us_per_qp_best": 1e6 * min(kernel_times) / sizes.kernel,
            "problems": sizes.kernel,
            "repeats": sizes.repeats,
        },
        "subset": {
            "problems": sub.size,
            "exact_ok": int(np.sum(ok_exact)),
            "exact_ok_interior": int(np.sum(interior)),
        },
        "polygon_bound": POLYGON_BOUND,
        "qpsolvers": {},
    }
    for solver in QP_SOLVERS:
        if solver not in qpsolvers.available_solvers:
            out["qpsolvers"][solver] = {"unavailable": _missing_solver(solver)}
            continue
        start = time.perf_counter()
        result = solve_qpsolvers(sub, solver)
        elapsed = time.perf_counter() - start
        diff = np.linalg.norm(result.u - u_exact, axis=-1) / sub.v_max
        ok = ok_exact & (result.status == FilterStatus.OK)
        us = 1e6 * elapsed / sub.size
        out["qpsolvers"][solver] = {
            "us_per_qp": us,
            "problems": sub.size,
            "exact_speedup": us / exact_us,
            "status_counts": _counts(result.status),
            "both_ok": int(np.sum(ok)),
            "max_diff_ok": _max(diff, ok),
            "max_diff_interior": _max(diff, ok & interior),
        }
    ref_solver = next((s for s in REFERENCE_SOLVERS if s in qpsolvers.available_solvers), None)
    if ref_solver is None:
        out["reference"] = {"unavailable": f"none of {REFERENCE_SOLVERS} is installed"}
        return out
    all_ok = exact.status == FilterStatus.OK
    all_interior = all_ok & (np.linalg.norm(exact.u, axis=-1) < INTERIOR * problem.v_max)
    ref = tight_reference(problem, all_ok, ref_solver)
    diff = np.linalg.norm(ref.pop("u") - exact.u, axis=-1) / problem.v_max
    done = all_ok & np.isfinite(diff)
    excess = max(ref["max_radial_excess"], 0.0)
    out["reference"] = {
        "solver": ref_solver,
        "description": (
            f"{ref_solver} (via qpsolvers) on every valid row as assembled, speed disc as a "
            f"circumscribed {_START_SIDES}-gon refined by tangent cutting planes at the solution's "
            f"direction until |u| <= v_max (1 + {_CUT_TOL:g}) (at most {_MAX_CUTS} cuts); all "
            "problems the exact solver solved with status ok"
        ),
        **ref,
        # a point outside the disc by e v_max is within sqrt(2e + e^2) v_max of the disc solution
        "error_bound": float(np.sqrt(2.0 * excess + excess**2)),
        "compared": int(np.sum(done)),
        "max_diff": _max(diff, done),
        "max_diff_interior": _max(diff, done & all_interior),
        "max_diff_boundary": _max(diff, done & ~all_interior),
    }
    return out
