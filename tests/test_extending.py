"""README "Extending", followed literally: a toy barrier kind and a toy robot model, each added
as the guide says (an entry class appended to its table; the model's name to
``config.DYNAMICS``), are enforced and moved by every entry point: ``BatchedEnv``, the
PettingZoo env, ``SafetyFilter`` and ``simulate``.

The tables are patched in a fresh process run as plain Python (``NUMBA_DISABLE_JIT=1``, the
supported debugging mode), so the patched tables take effect without a compile and the numba
cache is never touched.
"""

from pathlib import Path
from typing import NamedTuple

import numpy as np
from test_plain_python import run_plain

from splitcbf_env.safety.problem import RowKind

TESTS = Path(__file__).resolve().parent

FENCE = 30.0  # the toy barrier: no robot's centre may pass x = FENCE
SLOW = 0.5  # the toy model covers SLOW of the filtered step
DT = 0.05
STEPS = 80
GAIN = 2.0  # the class-K gain: kappa(h) = GAIN h


class Fence(NamedTuple):
    """A toy barrier kind: the half-plane x <= FENCE at the control point, h = FENCE - p_x,
    dh/dp = (-1, 0). It reuses ``RowKind.OBSTACLE``'s code and level (a test cannot add a
    ``RowKind`` member), so infos and summaries count its rows as obstacle rows."""

    code: int = int(RowKind.OBSTACLE)
    level: int = RowKind.OBSTACLE.level

    def candidates(kind, c, s, e, i, ctx):
        """One fence."""
        return 1

    def jet(kind, c, s, e, i, q, ctx):
        """The half-plane's barrier, every robot's in full."""
        return True, FENCE - ctx.p[i, 0], -1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, kind.level, 0

    def most(kind, c):
        """One fence."""
        return 1


class Sluggish(NamedTuple):
    """A toy robot model in the style of ``fused/models/single_integrator.py``: filtered at its
    centre, moved by x[k+1] = x[k] + SLOW dt u, no input rows."""

    code: int = 3  # after single_integrator, unicycle and double_integrator
    inputs: int = 0
    velocity_state: bool = False

    def control_point(model, c, x, heading, i):
        """p = x."""
        return x[i, 0], x[i, 1]

    def reference(model, c, i, ux, uy, v0, v1):
        """The reference velocity itself."""
        return ux, uy

    def row(model, c, h, gx, gy, h_t, d1, d2, share):
        """Eq. 17, as the single integrator writes it."""
        from splitcbf_env.fused.models.single_integrator import SingleIntegrator

        return SingleIntegrator().row(c, h, gx, gy, h_t, d1, d2, share)

    def move(model, c, i, x0, x1, theta, v0, v1, ux, uy):
        """x + SLOW dt u, moving at SLOW u; no model inputs (NaN), no state v."""
        return (
            x0 + SLOW * c.dt * ux,
            x1 + SLOW * c.dt * uy,
            theta,
            SLOW * ux,
            SLOW * uy,
            np.nan,
            np.nan,
            0.0,
            0.0,
        )

    def input_row(model, c, heading, v, i, r):
        """None (``inputs`` is 0): never called."""
        return 0.0, 0.0, 0.0


def extend() -> None:
    """Follow the guide: append the entries to their tables and the name to ``DYNAMICS``
    (assigning the module attributes: this process exists for it)."""
    from splitcbf_env import config
    from splitcbf_env.fused import barriers, models

    toy = Sluggish()
    assert toy.code == len(models.MODELS) == len(config.DYNAMICS)  # its index in both
    barriers.BARRIERS = (*barriers.BARRIERS, Fence())
    models.MODELS = (*models.MODELS, toy)
    config.DYNAMICS = (*config.DYNAMICS, "sluggish")


def fenced(deadline: float):
    """A sluggish robot and a single integrator, each with a task beyond the fence due at
    ``deadline``."""
    from splitcbf_env.config import ControllerConfig, Robot, Scenario, Task

    return Scenario(
        name="fenced",
        dt=DT,
        horizon=STEPS * DT,
        robots=(Robot((18.0, 10.0), 5.0, 15.0, "sluggish"), Robot((0.0, 60.0), 5.0, 15.0)),
        tasks=(Task((100.0, 10.0), 10.0, deadline), Task((100.0, 60.0), 10.0, deadline)),
        controller=ControllerConfig(gain=GAIN),
    )


def check_path(x) -> None:
    """Centres ``x`` (T+1, N, 2) of robots driven at the fence: none passes it, both end pressed
    against it."""
    assert np.all(x[..., 0] <= FENCE + 1e-9), np.max(x[..., 0])
    assert np.all(x[-1, :, 0] > FENCE - 3.0), x[-1]


def check_env(x, u_first) -> None:
    """Centres ``x`` (T+1, N, 2) of an env pushed at the fence at top speed from the starts,
    where the filter keeps the first reference ``u_first`` (N, 2): the first step follows each
    robot's model (the sluggish one covers SLOW of it)."""
    check_path(x)
    np.testing.assert_allclose(x[1] - x[0], DT * np.array([SLOW, 1.0])[:, None] * u_first)


def check_batched(scenario) -> None:
    """``BatchedEnv`` pushed at the fence at top speed (velocity mode), two copies."""
    from splitcbf_env import BatchedEnv

    env = BatchedEnv(scenario, 2, action_mode="velocity")
    tr = env.reset(seed=0)
    push = np.tile([1.0, 0.0], (2, 2, 1))
    xs, first = [tr.state.x], env.step(push)
    xs.append(first.state.x)
    for _ in range(STEPS - 1):
        tr = env.step(push)
        xs.append(tr.state.x)
    np.testing.assert_array_equal(first.info["u_nominal"], 15.0 * push)
    x = np.array(xs)
    for e in range(2):
        check_env(x[:, e], first.info["u_nominal"][e])
    assert not np.any(tr.info["relaxed"][..., int(RowKind.OBSTACLE)])


def check_parallel(scenario) -> None:
    """The PettingZoo parallel env pushed at the fence at top speed (velocity mode)."""
    from splitcbf_env.envs.parallel_env import SplitCBFParallelEnv

    env = SplitCBFParallelEnv(scenario, action_mode="velocity")
    env.reset(seed=0)
    xs, nominal = [env.world_state.x[0]], []
    for _ in range(STEPS):
        _, _, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
        xs.append(env.world_state.x[0])
        nominal.append([infos[a]["u_nominal"] for a in env.possible_agents])
    check_env(np.array(xs), np.array(nominal[0]))


def check_simulate(scenario) -> None:
    """``simulate``'s CBF baseline, driven at the fence by deadlines it cannot make in time
    (the sluggish robot moves at SLOW of the speed disc at most, and does reach that speed)."""
    from splitcbf_env.simulate import simulate

    traj, summary = simulate(scenario)
    check_path(traj.x)
    np.testing.assert_allclose(traj.x[1:], traj.x[:-1] + DT * traj.u, rtol=0, atol=1e-12)
    speed = np.max(np.linalg.norm(traj.u, axis=-1), axis=0)
    np.testing.assert_allclose(speed, [SLOW * 15.0, 15.0], rtol=1e-6)
    assert summary["relaxed_by_kind"]["obstacle"] == 0


def check_safety_filter(scenario) -> None:
    """``SafetyFilter`` at positions the caller moves by its answers: every robot's rows include
    the fence's (G = -dh/dp = (1, 0), b = kappa(h) = GAIN (FENCE - x)), and the answers never
    pass it."""
    from splitcbf_env import SafetyFilter

    f = SafetyFilter(scenario)
    x = f.world.x0.copy()
    f.reset(x)
    for k in range(STEPS):
        out = f(x, np.tile([15.0, 0.0], (2, 1)), k * DT)
        problem = out.result.problem
        for i in range(2):
            fence = np.flatnonzero(problem.valid[i] & (problem.kind[i] == int(RowKind.OBSTACLE)))
            assert fence.size == 1, "the scenario has no obstacles: one row, the fence's"
            np.testing.assert_array_equal(problem.G[i, fence[0]], [1.0, 0.0])
            np.testing.assert_allclose(problem.b[i, fence[0]], GAIN * (FENCE - x[i, 0]))
        x = x + DT * out.u
    check_path(x[None])


def follow_the_guide() -> None:
    """Run in the plain-Python process: extend the tables, then check every entry point."""
    import numba

    assert numba.config.DISABLE_JIT
    extend()
    for check in (check_batched, check_parallel, check_safety_filter):
        check(fenced(deadline=60.0))  # the deadline rows stay inactive: the push is the reference
    check_simulate(fenced(deadline=7.0))


def test_a_toy_barrier_and_a_toy_model_added_as_the_guide_says_reach_every_entry_point(tmp_path):
    code = "import sys; sys.path.insert(0, sys.argv[1]); import test_extending; "
    run_plain(code + "test_extending.follow_the_guide()", str(TESTS), cwd=tmp_path)
