"""The fused compiled step equals the numpy reference step over whole episodes (issue 11).

Two batched envs, one per engine, start from the same seeds and take the same seeded random
actions (some outside [-1, 1], so clipping is exercised); every transition must agree: the state
to 1e-9, rewards and infos to 1e-9, observations to one float32 rounding, flags exactly.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from splitcbf_env import families
from splitcbf_env.config import BUILTIN_SCENARIOS, Communication, Scenario, load_scenario
from splitcbf_env.core.world import WorldState
from splitcbf_env.envs.batched import BatchedEnv, Transition
from splitcbf_env.envs.infos import INFO_KEYS

TOL = 1e-9


def _agree(ref: Transition, fused: Transition, where: str) -> None:
    for field in WorldState.__slots__:
        if field == "covered":  # the coverage grids: the fused engine's alone (docs/model.md §9.5)
            continue
        a, b = getattr(ref.state, field), getattr(fused.state, field)
        assert a.dtype == b.dtype, f"{where}: state.{field} dtype"
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=0, atol=TOL, err_msg=f"{where}: state.{field}")
        else:
            np.testing.assert_array_equal(b, a, err_msg=f"{where}: state.{field}")
    np.testing.assert_allclose(fused.reward, ref.reward, rtol=0, atol=TOL, err_msg=where)
    ulp = np.spacing(np.abs(ref.obs)).astype(np.float64)
    gap = np.abs(fused.obs.astype(np.float64) - ref.obs.astype(np.float64))
    assert fused.obs.dtype == np.float32 and np.all(gap <= TOL + ulp), f"{where}: obs"
    np.testing.assert_array_equal(fused.terminated, ref.terminated, err_msg=where)
    np.testing.assert_array_equal(fused.truncated, ref.truncated, err_msg=where)
    assert list(fused.info) == list(INFO_KEYS) == list(ref.info)
    for key in INFO_KEYS:
        a, b = ref.info[key], fused.info[key]
        assert a.shape == b.shape and a.dtype == b.dtype, f"{where}: info[{key!r}]"
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=0, atol=TOL, err_msg=f"{where}: {key}")
        else:
            np.testing.assert_array_equal(b, a, err_msg=f"{where}: info[{key!r}]")


def _episodes(
    scenario: str | Scenario,
    *,
    copies: int = 3,
    steps: int | None = None,
    seed: int = 0,
    **options: object,
) -> int:
    """Step both engines side by side (auto-resetting ended copies); returns the steps run."""
    ref = BatchedEnv(scenario, copies, engine="reference", **options)  # type: ignore[arg-type]
    fused = BatchedEnv(scenario, copies, engine="fused", **options)  # type: ignore[arg-type]
    assert (ref.engine, fused.engine) == ("reference", "fused")
    _agree(ref.reset(seed=seed), fused.reset(seed=seed), "reset")
    rng = np.random.default_rng(seed)
    total = ref.max_cycles + 5 if steps is None else steps
    for k in range(total):
        act = rng.uniform(-1.2, 1.2, (copies, ref.n_robots, 2))
        a, b = ref.step(act), fused.step(act)
        _agree(a, b, f"{ref.scenario.name} step {k}")
        if np.any(a.done):
            _agree(ref.reset(mask=a.done), fused.reset(mask=b.done), f"reset at {k}")
    return total


@pytest.mark.parametrize("mode", ["coverage", "velocity"])
@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_builtins_agree_over_whole_episodes(name: str, mode: str) -> None:
    assert _episodes(name, action_mode=mode, randomize=5.0) > 100


FAMILY_CASES = {
    "unblocked": lambda s: families.unblocked(s),
    "blocked": lambda s: families.blocked(s),
    "blocked_paper": lambda s: families.blocked(s, protocol="paper"),
    "failure": lambda s: families.failure(s),
    "crossing_moving": lambda s: families.crossing_paths(s, moving=True),
    "unicycles": lambda s: families.as_unicycles(load_scenario("paper_s2"), s),
    "unicycle_crossing": lambda s: families.as_unicycles(families.crossing_paths(s), s),
    "limited_comm": lambda s: replace(
        families.failure(s), communication=Communication(range=100.0, dropout=0.1)
    ),
    "comm_range_only": lambda s: replace(
        load_scenario("multi_task"), communication=Communication(range=150.0)
    ),
}


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("case", sorted(FAMILY_CASES))
def test_seeded_families_agree(case: str, seed: int) -> None:
    _episodes(FAMILY_CASES[case](seed), seed=seed, randomize=3.0, action_mode="velocity")


@pytest.mark.parametrize("rate", [0.05, 0.5])
def test_random_failures_agree(rate: float) -> None:
    _episodes("paper_s2", copies=4, failure_rate=rate, seed=7)


def test_team_rewards_and_observation_slots_agree() -> None:
    from splitcbf_env.core.observations import ObservationConfig
    from splitcbf_env.core.rewards import RewardConfig

    _episodes(
        "search",
        steps=120,
        reward=RewardConfig(team=False, energy=0.3),
        observation=ObservationConfig(teammates=9, obstacles=0, targets=7),
    )


def test_large_team_agrees_with_the_grid_path() -> None:
    """70 robots: the dense compiled loops against the reference path's grid."""
    base = load_scenario("paper_s1")
    robots = tuple(
        replace(base.robots[0], position=(60.0 * (i % 10) - 270.0, 60.0 * (i // 10) - 200.0))
        for i in range(70)
    )
    big = replace(base, robots=robots, connectivity=None)
    auto = BatchedEnv(big, 1)
    assert auto.engine == "reference"  # auto leaves large teams on the grid path
    _episodes(big, copies=2, steps=40, action_mode="velocity")


def test_threaded_batches_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """Copies split over worker threads (three chunks of 2-3 copies) step as one thread does."""
    from splitcbf_env.fused import step

    monkeypatch.setattr(step, "THREADS", 3)
    monkeypatch.setattr(step, "PARALLEL_MIN_COPIES", 2)
    monkeypatch.setattr(step, "_POOL", None)
    _episodes("multi_task", copies=7, steps=60, randomize=10.0)


def test_engine_option_is_validated() -> None:
    with pytest.raises(ValueError, match="engine must be one of"):
        BatchedEnv("paper_s1", engine="numba")
    with pytest.raises(ValueError, match="engine='fused' runs the exact solver only"):
        BatchedEnv("paper_s1", engine="fused", backend="off")
    assert BatchedEnv("paper_s1", backend="off").engine == "reference"
    assert BatchedEnv("paper_s1").engine == "fused"
    import splitcbf_env

    with pytest.raises(ValueError, match="engine must be one of"):
        splitcbf_env.parallel_env("paper_s1", engine="numba")
    with pytest.raises(ValueError, match="engine must be one of"):
        splitcbf_env.make_vec_env("paper_s1", 2, engine="numba")
    assert splitcbf_env.parallel_env("paper_s1", engine="reference").core.engine == "reference"


def test_non_finite_state_raises_the_same_error_in_both_engines() -> None:
    from splitcbf_env.engine import FilterInputError

    messages = []
    for engine in ("reference", "fused"):
        env = BatchedEnv("paper_s1", 2, engine=engine)
        env.reset(seed=0)
        x = env.state.x.copy()
        x[1, 3] = np.nan
        env._state = replace(env.state, x=x)
        with pytest.raises(FilterInputError, match="robot 3 of env 1") as err:
            env.step(np.zeros((2, env.n_robots, 2)))
        messages.append(str(err.value))
    assert messages[0] == messages[1]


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


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(FAMILY_CASES))
def test_seeded_family_sweep_agrees(case: str) -> None:
    """Five more seeds per family, alternating action modes, some with random failures."""
    for seed in range(3, 8):
        _episodes(
            FAMILY_CASES[case](seed),
            seed=seed,
            randomize=3.0,
            action_mode=("velocity", "coverage")[seed % 2],
            failure_rate=0.1 if seed % 3 == 0 else 0.0,
        )
