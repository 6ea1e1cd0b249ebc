"""Behaviour is pinned: `simulate` reproduces the trajectories recorded before the refactors."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from splitcbf_env import BatchedEnv, families, load_scenario
from splitcbf_env.config import Communication
from splitcbf_env.simulate import simulate

REF = Path(__file__).parent / "reference"
CASES = {
    "paper_s1": lambda: load_scenario("paper_s1"),
    "paper_s2": lambda: load_scenario("paper_s2"),
    "multi_task": lambda: load_scenario("multi_task"),
    "search": lambda: load_scenario("search"),
    "blocked_3": lambda: families.blocked(3),
    "blocked_3_paper": lambda: families.blocked(3, "paper"),
    "unblocked_14": lambda: families.unblocked(14),
    "paper_s1_unicycle": lambda: load_scenario("paper_s1_unicycle"),
    "crossing": lambda: load_scenario("crossing"),
    "failure": lambda: load_scenario("failure"),
    "corridor": lambda: load_scenario("corridor"),
    "paper_s1_double": lambda: load_scenario("paper_s1_double"),
    "failure_comm": lambda: replace(
        load_scenario("failure"), communication=Communication(range=150.0, dropout=0.3)
    ),
}

ENV_STEPS = 40
"""Steps of each pinned env episode (two copies, seeded starts and actions)."""

ENV_CASES = {
    "paper_s1": ("paper_s1", {}),
    "paper_s2": ("paper_s2", {}),
    "multi_task": ("multi_task", {"action_mode": "velocity"}),
    "search": ("search", {"randomize": 30.0}),
    "paper_s1_unicycle": ("paper_s1_unicycle", {"randomize": 10.0}),
    "crossing": ("crossing", {"action_mode": "velocity"}),
    "failure": ("failure", {"failure_rate": 0.05}),
    "paper_s1_double": ("paper_s1_double", {"randomize": 10.0}),
    "failure_comm": (CASES["failure_comm"], {"randomize": 20.0}),
}
"""Env episodes pinned through ``BatchedEnv`` (observations, rewards, infos): name -> scenario
and env options."""

ENV_KEYS = ("obs", "reward", "x", "alpha", "u_safe", "filter_status", "slack", "collision")


def env_episode(name: str) -> dict[str, np.ndarray]:
    """The pinned quantities of the env case ``name`` over :data:`ENV_STEPS` steps."""
    scenario, options = ENV_CASES[name]
    env = BatchedEnv(scenario() if callable(scenario) else scenario, 2, **options)
    rng = np.random.default_rng(7)
    tr = env.reset(seed=11)
    series: dict[str, list[np.ndarray]] = {key: [] for key in ENV_KEYS}
    for _ in range(ENV_STEPS):
        tr = env.step(rng.uniform(-1.0, 1.0, (2, env.n_robots, 2)))
        got = {"obs": tr.obs, "reward": tr.reward, "x": tr.state.x, "alpha": tr.state.alpha}
        got |= {key: tr.info[key] for key in ENV_KEYS[4:]}
        for key in ENV_KEYS:
            series[key].append(np.array(got[key]))
    return {key: np.stack(values) for key, values in series.items()}


@pytest.mark.parametrize("name", sorted(CASES))
def test_simulate_matches_recorded_trajectory(name):
    ref = np.load(REF / f"{name}.npz")
    traj, summary = simulate(CASES[name]())
    arrays = traj.arrays()
    for key in ref.files:  # t, x, u, alpha, h; v and a for double integrators
        np.testing.assert_allclose(arrays[key], ref[key], rtol=0, atol=1e-9, err_msg=key)
    recorded = json.loads((REF / "summaries.json").read_text())[name]
    for got, want in zip(summary["tasks"], recorded["tasks"], strict=True):
        assert got["satisfied_by"] == want["satisfied_by"]
        assert got["missed"] == want["missed"]
        assert got["satisfied_at"] == pytest.approx(want["satisfied_at"], abs=1e-9)


@pytest.mark.parametrize("name", sorted(ENV_CASES))
def test_env_episode_matches_recorded(name):
    ref = np.load(REF / f"env_{name}.npz")
    got = env_episode(name)
    for key in ENV_KEYS:
        if got[key].dtype.kind == "f":
            np.testing.assert_allclose(
                got[key], ref[key], rtol=0, atol=1e-6 if key == "obs" else 1e-9, err_msg=key
            )
        else:
            np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
