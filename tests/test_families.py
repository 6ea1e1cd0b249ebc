"""Seeded scenario families (docs/model.md §3 "Hand-over"): the default protocol's success rates."""

import functools

import numpy as np
import pytest

from splitcbf_env.families import blocked, failure, unblocked
from splitcbf_env.simulate import simulate

pytestmark = pytest.mark.slow


@functools.cache
def family_run(family, seed, protocol):
    """``simulate`` of one family scenario, once per test process (tests/test_failures.py reads
    the same runs of the failure family); the callers only read the result."""
    return simulate(family(seed, protocol))


def outcomes(family, protocol, seeds):
    met, collisions = [], 0
    for seed in seeds:
        _, summary = family_run(family, seed, protocol)
        met.append(all(t["satisfied"] for t in summary["tasks"]))
        for task in summary["tasks"]:  # the margin is lost only where a deadline row was relaxed
            assert task["margin_met"] is not False or task["deadline_relaxed_steps"] > 0
        collisions += summary["robot_collisions"] + summary["obstacle_collisions"]
    return np.mean(met), collisions


def test_blocked_family_is_what_it_claims():
    for seed in range(50):
        s = blocked(seed)
        h0 = [
            s.tasks[0].deadline
            - (np.linalg.norm(np.subtract(r.position, s.tasks[0].center)) - s.tasks[0].radius)
            / r.v_max
            for r in s.robots
        ]
        assert int(np.argmax(h0)) == 0  # the blocked robot holds the largest share
        assert 6.0 <= h0[1] <= 9.0  # the clear robot has 6-9 s to spare
        a, c, o = (
            np.array(p) for p in (s.robots[0].position, s.tasks[0].center, s.obstacles[0].center)
        )
        d, e = c - a, o - a
        assert abs(d[0] * e[1] - d[1] * e[0]) / np.linalg.norm(d) < 1e-9  # head-on


def test_handover_protocol_meets_blocked_deadlines():
    rate, collisions = outcomes(blocked, "handover", range(50))
    print(f"\nblocked family, 50 scenarios: handover protocol meets {rate:.0%}")
    assert rate >= 0.9 and collisions == 0


def test_paper_protocol_rate_on_blocked_family():
    """Reported beside the default (README): as docs/model.md §3 explains, the paper's rule loses them."""
    rate, collisions = outcomes(blocked, "paper", range(50))
    print(f"\nblocked family, 50 scenarios: paper protocol meets {rate:.0%}")
    assert rate <= 0.1 and collisions == 0


def test_unblocked_family_meets_deadlines_without_collisions():
    rate, collisions = outcomes(unblocked, "handover", range(60))
    print(f"\nunblocked family, 60 scenarios: handover protocol meets {rate:.0%}")
    assert rate >= 0.95
    assert collisions == 0


@pytest.mark.parametrize("protocol", ["handover", "paper"])
def test_failure_family_meets_deadlines_without_collisions(protocol):
    """The largest-share robot fails; renormalisation hands its share on (docs/model.md §9.1)."""
    rate, collisions = outcomes(failure, protocol, range(50))
    print(f"\nfailure family, 50 scenarios: {protocol} protocol meets {rate:.0%}")
    assert rate >= 0.9 and collisions == 0
