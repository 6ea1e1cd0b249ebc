"""Behaviour is pinned: `simulate` reproduces the trajectories recorded before the refactors."""

import json
from pathlib import Path

import numpy as np
import pytest

from splitcbf_env import families, load_scenario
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
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_simulate_matches_recorded_trajectory(name):
    ref = np.load(REF / f"{name}.npz")
    traj, summary = simulate(CASES[name]())
    arrays = traj.arrays()
    for key in ("t", "x", "u", "alpha", "h"):
        np.testing.assert_allclose(arrays[key], ref[key], rtol=0, atol=1e-9, err_msg=key)
    recorded = json.loads((REF / "summaries.json").read_text())[name]
    for got, want in zip(summary["tasks"], recorded["tasks"], strict=True):
        assert got["satisfied_by"] == want["satisfied_by"]
        assert got["missed"] == want["missed"]
        assert got["satisfied_at"] == pytest.approx(want["satisfied_at"], abs=1e-9)
