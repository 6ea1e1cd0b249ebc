"""The compiled step's own behaviour: threads, pickling, forks, large teams, bad state, and the
qpsolvers backend on the compiled rows.

Its numbers over whole episodes are guarded by the recorded outputs of tests/test_pinned.py (and
tests/test_plain_python.py runs the same kernels as plain Python against them).
"""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from splitcbf_env import FilterInputError
from splitcbf_env.config import Communication, Scenario, load_scenario
from splitcbf_env.core.observations import ObservationConfig
from splitcbf_env.core.rewards import RewardConfig
from splitcbf_env.core.world import WorldState
from splitcbf_env.envs.batched import BatchedEnv, Transition
from splitcbf_env.envs.infos import INFO_KEYS
from splitcbf_env.fused.step import FusedStep
from splitcbf_env.safety.problem import FilterStatus
from splitcbf_env.safety.qp_backend import POLYGON_ERROR

TOL = 1e-9


def _agree(ref: Transition, fused: Transition, where: str, tol: float = TOL) -> None:
    for field in WorldState.__slots__:
        if field == "covered":  # the coverage grids: the fused engine's alone (docs/model.md §9.5)
            continue
        a, b = getattr(ref.state, field), getattr(fused.state, field)
        assert a.dtype == b.dtype, f"{where}: state.{field} dtype"
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=0, atol=tol, err_msg=f"{where}: state.{field}")
        else:
            np.testing.assert_array_equal(b, a, err_msg=f"{where}: state.{field}")
    np.testing.assert_allclose(fused.reward, ref.reward, rtol=0, atol=tol, err_msg=where)
    ulp = np.spacing(np.abs(ref.obs)).astype(np.float64)
    gap = np.abs(fused.obs.astype(np.float64) - ref.obs.astype(np.float64))
    assert fused.obs.dtype == np.float32 and np.all(gap <= tol + ulp), f"{where}: obs"
    np.testing.assert_array_equal(fused.terminated, ref.terminated, err_msg=where)
    np.testing.assert_array_equal(fused.truncated, ref.truncated, err_msg=where)
    assert list(fused.info) == list(INFO_KEYS) == list(ref.info)
    for key in INFO_KEYS:
        a, b = ref.info[key], fused.info[key]
        assert a.shape == b.shape and a.dtype == b.dtype, f"{where}: info[{key!r}]"
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=0, atol=tol, err_msg=f"{where}: {key}")
        else:
            np.testing.assert_array_equal(b, a, err_msg=f"{where}: info[{key!r}]")


def _run(scenario: str | Scenario, copies: int, steps: int, seed: int = 0, **options: object):
    """Every transition of seeded random actions (some outside [-1, 1]), auto-resetting."""
    env = BatchedEnv(scenario, copies, **options)  # type: ignore[arg-type]
    out = [env.reset(seed=seed)]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        out.append(env.step(rng.uniform(-1.2, 1.2, (copies, env.n_robots, 2))))
        if np.any(out[-1].done):
            out.append(env.reset(mask=out[-1].done))
    return out


TOL_QP = float(np.sqrt(2.0 * POLYGON_ERROR))
"""qpsolvers' speed disc is a 128-gon: where a row cuts the disc near an edge, the optimum moves
along the row by up to this times v_max (the half-chord of a radial gap of ``POLYGON_ERROR``)."""


def _same_answer(exact: np.ndarray, osqp: np.ndarray) -> None:
    """qpsolvers' statuses for the exact solver's: ``ok`` where it is, and where the exact solver
    relaxed, ``relaxed`` or ``fallback`` (an infeasible set: the exact answer was used)."""
    ok = exact == FilterStatus.OK
    np.testing.assert_array_equal(osqp[ok], FilterStatus.OK)
    assert np.all(np.isin(osqp[~ok], (FilterStatus.RELAXED, FilterStatus.FALLBACK)))


def test_the_qpsolvers_backend_solves_the_compiled_rows_as_the_exact_solver_does() -> None:
    """At the states of an episode, the compiled rows solved by qpsolvers (OSQP) give the exact
    solver's velocities, to the error of qpsolvers' 128-gon speed disc (:data:`TOL_QP`)."""
    env = BatchedEnv("crossing", 2, randomize=5.0)
    cfg = {"velocity_mode": True, "observation": ObservationConfig(), "reward": RewardConfig()}
    exact = FusedStep(env.world, backend="exact", **cfg)
    osqp = FusedStep(env.world, backend="qpsolvers", **cfg)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(25):
        u_ref = rng.uniform(-1.0, 1.0, (2, env.n_robots, 2)) * env.world.v_max[None, :, None]
        a, b = exact.filter(env.state, u_ref), osqp.filter(env.state, u_ref)
        _same_answer(a.status, b.status)
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=TOL_QP * float(env.world.v_max.max()))
        env.step(u_ref / env.world.v_max[None, :, None])


@pytest.mark.parametrize("name", ["paper_s2", "paper_s1_unicycle"])
def test_safety_filter_with_qpsolvers_answers_as_the_exact_backend(name: str) -> None:
    """``SafetyFilter`` with qpsolvers (the compiled rows solved outside, then the same motion
    kernel): the exact backend's velocities, unicycle inputs, statuses and coefficients."""
    from splitcbf_env import SafetyFilter

    filters = [SafetyFilter(name, backend) for backend in ("exact", "qpsolvers")]
    for f in filters:
        f.reset()
    world, rng = filters[0].world, np.random.default_rng(1)
    x, heading = world.x0.copy(), world.heading0.copy()
    tol = TOL_QP * float(world.v_max.max())
    for k in range(1, 6):
        u_nom = rng.uniform(-20.0, 20.0, x.shape)
        a, b = (f(x, u_nom, 0.05 * k, heading=heading) for f in filters)
        _same_answer(a.status, b.status)
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=tol)
        np.testing.assert_allclose(b.u_unicycle, a.u_unicycle, rtol=0, atol=10 * tol)
        np.testing.assert_allclose(b.alpha, a.alpha, rtol=0, atol=1e-9)
        assert b.result.problem is not None and b.result.u.shape == (world.n_robots, 2)
        x = x + 0.05 * a.u
        heading = heading + 0.05 * np.nan_to_num(a.u_unicycle[:, 1])


def test_a_team_of_250_with_limited_communication_steps_safely() -> None:
    """250 robots (a lattice wider than the sensing range, three far outliers) with range and
    dropout: sparse links, robot rows and teammate slots through the compiled grid keep every
    robot apart, every value finite and each task's shares (alpha + held) summing to one."""
    base = load_scenario("paper_s1")
    spots = [(45.0 * (i % 25) - 300.0, 45.0 * (i // 25) - 100.0) for i in range(247)]
    spots += [(3000.0, 0.0), (-2500.0, 1800.0), (3000.0, 30.0)]
    robots = tuple(replace(base.robots[0], position=p, radius=12.0) for p in spots)
    big = replace(
        base,
        robots=robots,
        connectivity=None,
        sensing=replace(base.sensing, range=40.0),
        communication=Communication(range=110.0, dropout=0.2),
    )
    steps = [tr for tr in _run(big, 2, 15, randomize=8.0, action_mode="velocity") if tr.step]
    assert len(steps) == 15
    for tr in steps:
        assert np.all(np.isfinite(tr.obs)) and np.all(np.isfinite(tr.state.x))
        assert not np.any(tr.step.robot_collision)
        shares = np.sum(tr.state.alpha + tr.state.held, axis=-1)
        pending = tr.state.pending
        np.testing.assert_allclose(shares[pending], 1.0, atol=1e-9)


def test_threaded_batches_step_as_one_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """Copies split over worker threads (three chunks of 2-3 copies) step as one thread does."""
    from splitcbf_env.fused import step

    one = _run("multi_task", 7, 60, randomize=10.0)
    monkeypatch.setattr(step, "THREADS", 3)
    monkeypatch.setattr(step, "PARALLEL_MIN_COPIES", 2)
    monkeypatch.setattr(step, "_POOL", None)
    for k, (a, b) in enumerate(zip(one, _run("multi_task", 7, 60, randomize=10.0), strict=True)):
        _agree(a, b, f"transition {k}", tol=0.0)


def test_the_engine_option_is_gone() -> None:
    import splitcbf_env

    with pytest.raises(TypeError, match="engine"):
        BatchedEnv("paper_s1", engine="fused")  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="engine"):
        splitcbf_env.parallel_env("paper_s1", engine="fused")


def test_non_finite_state_raises_a_filter_input_error_naming_the_robot() -> None:
    env = BatchedEnv("paper_s1", 2)
    env.reset(seed=0)
    x = env.state.x.copy()
    x[1, 3] = np.nan
    env._state = replace(env.state, x=x)
    with pytest.raises(
        FilterInputError, match=r"robot 3 of env 1 at step 0: u_ref=.*x=\[nan, nan\]"
    ):
        env.step(np.zeros((2, env.n_robots, 2)))


def test_a_pickled_fused_env_continues_identically() -> None:
    import pickle

    env = BatchedEnv("multi_task", 2, randomize=5.0)
    env.reset(seed=3)
    act = np.random.default_rng(0).uniform(-1, 1, (30, 2, env.n_robots, 2))
    for a in act[:10]:
        env.step(a)
    twin = pickle.loads(pickle.dumps(env))
    for a in act[10:]:
        _agree(env.step(a), twin.step(a), "pickled copy")


def test_read_only_states_step_through_the_same_compiled_entry() -> None:
    """A state whose arrays are read-only (a ``Transition``'s) is copied to the kernels' one
    array type (``to_state``): it steps exactly as the writable state, through the one compiled
    entry (``FusedStep._run``, a ``core.compiled.Entry``), so no second compile."""
    env = BatchedEnv("multi_task", 2, randomize=5.0)
    tr = env.reset(seed=1)
    action = np.random.default_rng(2).uniform(-1, 1, (2, env.n_robots, 2))
    fused, names = env._fused, [f.name for f in fields(WorldState)]
    writable = replace(tr.state, **{k: np.array(getattr(tr.state, k)) for k in names})
    frozen = replace(tr.state, **{k: getattr(writable, k).view() for k in names})
    for k in names:
        getattr(frozen, k).flags.writeable = False
    first = fused(writable, action)
    for state in (frozen, writable):
        again = fused(state, action)
        for k in names:
            np.testing.assert_array_equal(getattr(first[0], k), getattr(again[0], k))
        np.testing.assert_array_equal(first[1].obs, again[1].obs)
    assert len(fused._run._points) == 1


def _threaded_step_sum(queue: object) -> None:
    env = BatchedEnv("paper_s1", 130)
    env.reset(seed=0)
    queue.put(float(np.sum(env.step(np.zeros((130, env.n_robots, 2))).state.x)))  # type: ignore[attr-defined]


def test_a_forked_child_steps_threaded_batches(monkeypatch: pytest.MonkeyPatch) -> None:
    """The worker threads do not survive a fork: the child must start its own, not wait forever."""
    import multiprocessing

    from splitcbf_env.fused import step

    monkeypatch.setattr(step, "THREADS", 2)
    ctx = multiprocessing.get_context("fork")
    parent = ctx.Queue()
    _threaded_step_sum(parent)  # the parent's pool now exists
    assert step._POOL is not None
    child_queue = ctx.Queue()
    child = ctx.Process(target=_threaded_step_sum, args=(child_queue,))
    child.start()
    child.join(timeout=60)
    if child.is_alive():
        child.kill()
    assert child.exitcode == 0
    assert child_queue.get(timeout=5) == parent.get(timeout=5)
