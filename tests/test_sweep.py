"""``splitcbf sweep``: exact bounds, event counts against a serial recount, Ray, resume."""

import dataclasses
import json
import math

import numpy as np
import pytest

from splitcbf_env.errors import UsageError

pytest.importorskip("scipy")

from splitcbf_env import families
from splitcbf_env.agents import CBFBaseline, rollout
from splitcbf_env.cli import main
from splitcbf_env.config import ScenarioError, load_scenario
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.safety.problem import FilterStatus
from splitcbf_env.training.sweep import (
    EVENTS,
    FAMILIES,
    _read_done,
    clopper_pearson_upper,
    episode_events,
    summarize_events,
    sweep,
)


def test_clopper_pearson_against_known_values():
    assert clopper_pearson_upper(0, 100_000) == pytest.approx(2.9957e-5, rel=1e-4)
    for n in (1, 7, 50, 1000):
        assert clopper_pearson_upper(0, n) == pytest.approx(1 - 0.05 ** (1 / n), rel=1e-12)
    assert clopper_pearson_upper(1, 10) == pytest.approx(0.39416, abs=1e-5)  # tables
    assert clopper_pearson_upper(5, 5) == 1.0
    for k, n in ((1, 10), (3, 40), (17, 200)):  # the bound p solves P(X <= k | n, p) = 0.05
        p = clopper_pearson_upper(k, n)
        cdf = sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))
        assert cdf == pytest.approx(0.05, abs=1e-9)
    with pytest.raises(ValueError, match="0 <= k <= n"):
        clopper_pearson_upper(3, 2)


def _recount(seed, scenario=None, randomize=0.0):
    """Serial recount of one episode (the blocked family's by default) from the per-robot infos
    alone."""
    sc = families.blocked(seed) if scenario is None else scenario
    env = BatchedEnv(sc, 1, randomize=randomize)
    steps = rollout(env, CBFBaseline(env), seed)[1:]
    info = {k: np.stack([tr.info[k][0] for tr in steps]) for k in steps[0].info}
    status = info["filter_status"]
    serving = ~(info["tasks_satisfied"] | info["deadline_missed"]) & (info["h"] >= 0)
    sums = np.sum(np.where(serving, info["alpha"], 0.0), axis=1)  # over robots (T, M)
    has = np.any(serving, axis=1)
    speed = np.linalg.norm(info["u_safe"], axis=-1) > env.world.v_max * (1 + 1e-9)
    bad = np.any(has & (np.abs(sums - 1) > 1e-9), axis=1) | np.any(speed, axis=1)
    return {
        "missed_deadline": int(np.sum(info["deadline_missed"][-1, 0])),
        "early_warning": int(np.sum(np.any(info["deadline_warning"][:, 0], axis=0))),
        "relaxed_step": int(np.sum(np.any(status == FilterStatus.RELAXED, axis=1))),
        "qp_failure": int(np.sum(status == FilterStatus.FALLBACK)),
        "contacts": int(np.sum(info["collision"])),
        "invariant_break": int(np.sum(bad)),
    }


def test_sweep_counts_equal_a_serial_recount(tmp_path):
    report = sweep(family="blocked", episodes=4, seed=3, out=tmp_path, quiet=True)
    rows = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert [r["episode"] for r in rows] == [0, 1, 2, 3]
    for row in rows:
        expected = _recount(row["seed"])
        events = row["events"]
        assert events["collision"] + events["obstacle_overlap"] == expected.pop("contacts")
        assert {k: events[k] for k in expected} == expected
    assert sum(r["events"]["relaxed_step"] > 0 for r in rows) > 0  # the recount sees events
    summary = report["summary"]
    assert (
        summary
        == summarize_events(rows)
        == json.loads((tmp_path / "sweep.json").read_text())["summary"]
    )
    for event in EVENTS:
        k = sum(r["events"][event] > 0 for r in rows)
        assert summary[event]["episodes"] == k and summary[event]["rate"] == k / 4
        assert summary[event]["upper95"] == clopper_pearson_upper(k, 4)


def test_invariant_breaks_are_counted():
    env = BatchedEnv("paper_s1", 1)
    steps = rollout(env, CBFBaseline(env), 0)
    assert episode_events(steps, env.world.v_max, "exact")["invariant_break"] == 0
    tr = steps[5]
    broken = dataclasses.replace(tr.state, alpha=tr.state.alpha * 0.9)  # sum alpha = 0.9
    steps[5] = dataclasses.replace(tr, state=broken)
    assert episode_events(steps, env.world.v_max, "exact")["invariant_break"] == 1


def test_shares_held_under_limited_communication_are_no_invariant_break():
    """With [communication] the invariant is sum(alpha + held) = 1 (docs/failures.md)."""
    from splitcbf_env.config import Communication

    scenario = dataclasses.replace(families.failure(0), communication=Communication(range=100.0))
    env = BatchedEnv(scenario, 1)
    steps = rollout(env, CBFBaseline(env), 0)
    assert max(float(tr.state.held.max()) for tr in steps) > 0.1  # shares were held
    assert episode_events(steps, env.world.v_max, "exact")["invariant_break"] == 0


def _rows(folder):
    return {r["episode"]: r for r in map(json.loads, (folder / "episodes.jsonl").open())}


def test_sweep_on_ray_equals_serial_and_resumes(local_ray, tmp_path, capsys):
    sweep(scenario="paper_s2", randomize=25.0, episodes=4, out=tmp_path / "a", quiet=True)
    serial = _rows(tmp_path / "a")
    argv = ["sweep", "--scenario", "paper_s2", "--randomize", "25", "--workers", "2"]
    out = tmp_path / "b"
    assert main([*argv, "--episodes", "3", "--out", str(out), "--quiet"]) == 0
    assert _rows(out) == {e: serial[e] for e in range(3)}
    lines = (out / "episodes.jsonl").read_text().splitlines()
    kept = json.loads(lines[0])
    kept["events"]["relaxed_step"] = 999  # marks a kept episode: it must not run again
    cut = [json.dumps(kept), lines[1], lines[2][:17]]  # the last line cut short by a kill
    (out / "episodes.jsonl").write_text("\n".join(cut))
    assert main([*argv, "--episodes", "4", "--out", str(out), "--resume", "--quiet"]) == 0
    assert f"dropped the last line of {out / 'episodes.jsonl'}" in capsys.readouterr().out
    rows = _rows(out)
    assert sorted(rows) == [0, 1, 2, 3] and rows[kept["episode"]] == kept
    assert all(rows[e] == serial[e] for e in rows if e != kept["episode"])


def test_sweep_rejects_what_it_cannot_run(tmp_path, capsys):
    sweep(family="unblocked", episodes=1, out=tmp_path, quiet=True)
    with pytest.raises(UsageError, match="other settings \\(family: 'unblocked', now 'blocked'\\)"):
        sweep(family="blocked", episodes=2, out=tmp_path, resume=True, quiet=True)
    with pytest.raises(UsageError, match="exactly one of --family and --scenario"):
        sweep(episodes=2, out=tmp_path)


def test_an_invalid_family_scenario_is_left_out_and_listed(tmp_path, monkeypatch):
    def flaky(seed):
        if seed == 150:
            raise ScenarioError("robots[0] starts inside obstacles[0]")
        return families.blocked(seed)

    monkeypatch.setitem(FAMILIES, "blocked", flaky)
    report = sweep(family="blocked", episodes=2, seed=149, out=tmp_path, quiet=True)
    assert report["episodes"] == 1 and list(report["invalid_scenarios"]) == [150]
    assert report["summary"]["relaxed_step"]["upper95"] == 1.0  # n = 1, the event occurred


def test_failure_family_sweep(tmp_path):
    out = sweep(family="failure", episodes=3, out=tmp_path, quiet=True)
    assert out["episodes"] == 3 and out["summary"]["collision"]["episodes"] == 0


@pytest.mark.parametrize("scenario", ["blocked", "paper_s2"])
def test_episode_events_equal_a_recount_of_the_infos(scenario):
    """The compiled step's events (``Transition.step``) count what the per-robot infos show."""
    sc = families.blocked(3) if scenario == "blocked" else load_scenario(scenario)
    env = BatchedEnv(sc, 1, randomize=20.0)
    steps = rollout(env, CBFBaseline(env), 1)
    events = episode_events(steps, env.world.v_max, "exact")
    expected = _recount(1, sc, randomize=20.0)
    assert events["collision"] + events["obstacle_overlap"] == expected.pop("contacts")
    assert {k: events[k] for k in expected} == expected
    with pytest.raises(ValueError, match="transitions of steps"):
        episode_events(steps[:1] * 2, env.world.v_max, "exact")


def test_cut_files_of_a_sweep_are_named(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text('{"settings": {"pol')
    with pytest.raises(UsageError, match=r"sweep\.json is not valid JSON"):
        sweep(family="unblocked", episodes=1, out=tmp_path, resume=True, quiet=True)
    rows = tmp_path / "episodes.jsonl"
    rows.write_text('{"episode": 0}\n{"epi\n{"episode": 2}\n')
    with pytest.raises(UsageError, match="line 2 is not an episode's JSON row"):
        _read_done(rows)
    rows.write_text('{"episode": 0}\n{"episode": 1}\n{"epis')
    assert sorted(_read_done(rows)) == [0, 1]
    assert "dropped the last line" in capsys.readouterr().out


def test_sweep_default_folders_are_fresh_per_family(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["sweep", "--family", "unblocked", "--episodes", "1", "--quiet"]
    assert main(argv) == 0 and main(argv) == 0
    assert sorted(p.name for p in (tmp_path / "runs" / "sweep").iterdir()) == [
        "unblocked",
        "unblocked-2",
    ]
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 2
    assert "--out is required with --resume" in capsys.readouterr().err


def test_sweep_with_random_target_layouts(tmp_path, monkeypatch):
    """--randomize-targets: each episode's env draws its layout, the setting is recorded in
    sweep.json and a resume without it is refused."""
    from splitcbf_env.training import sweep as sweep_module

    made = []

    class Recording(BatchedEnv):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self.options.randomize_targets)

    monkeypatch.setattr(sweep_module, "BatchedEnv", Recording)
    argv = ["sweep", "--scenario", "search", "--episodes", "1", "--quiet", "--out", str(tmp_path)]
    assert main([*argv, "--randomize-targets"]) == 0
    report = json.loads((tmp_path / "sweep.json").read_text())
    assert report["settings"]["randomize_targets"] is True and made == [True]
    with pytest.raises(UsageError, match="other settings \\(randomize_targets: True, now False\\)"):
        sweep(scenario="search", episodes=1, out=tmp_path, resume=True, quiet=True)
