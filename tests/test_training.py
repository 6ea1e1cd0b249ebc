"""Training and evaluation commands: a short real run, determinism, counts, --no-filter."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from splitcbf_env.cli import main
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.training.evaluate import episode_metrics, evaluate


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    assert (
        main(
            [
                "train",
                "--scenario",
                "search",
                "--algo",
                "ppo",
                "--timesteps",
                "4096",
                "--num-envs",
                "2",
                "--seed",
                "0",
                "--out",
                str(out),
                "--quiet",
                "--set",
                "n_epochs=2",
            ]
        )
        == 0
    )
    return out


def test_train_writes_model_config_and_curve(trained):
    config = json.loads((trained / "config.json").read_text())
    assert config["algo"] == "ppo" and config["action_mode"] == "coverage"
    assert config["hyperparameters"]["n_epochs"] == 2  # --set reached the algorithm
    assert 0 < config["env_share"] < 1
    assert config["scenario"] == "search" and "[[robots]]" in config["scenario_toml"]
    assert (trained / "model.zip").is_file() and (trained / "scenario.toml").is_file()
    assert (trained / "progress.csv").read_text().startswith("timesteps,")
    assert any((trained / "tb").iterdir())
    assert any((trained / "checkpoints").iterdir())


def test_evaluate_loads_the_model_and_is_deterministic(trained, tmp_path):
    model = str(trained / "model.zip")
    argv = ["evaluate", "--scenario", "search", "--policy", model, "--episodes", "2", "--seed", "5"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "evaluation.json").read_text())
    b = json.loads((tmp_path / "b" / "evaluation.json").read_text())
    assert a == b and len(a["per_episode"]) == 2
    assert a["summary"]["deadlines_missed"]["mean"] == 0.0


def test_summary_counts_equal_the_per_step_infos():
    from splitcbf_env.agents import AdversarialPolicy, rollout

    env = BatchedEnv("paper_s2", action_mode="velocity", backend="off")
    history = rollout(env, AdversarialPolicy(env), seed=0)
    metrics = episode_metrics(history, env.world.dt, env.world.v_max)
    assert metrics["collisions"] == sum(int(np.sum(tr.info["collision"])) for tr in history[1:])
    assert metrics["collisions"] > 0
    assert metrics["deadlines_missed"] == np.sum(history[-1].state.missed)
    res = evaluate(
        "paper_s2", "random", 2, 0, safety_filter=True, action_mode="velocity", randomize=0.0
    )
    ep = res["per_episode"][0]
    assert res["summary"]["collisions"]["mean"] == np.mean(
        [e["collisions"] for e in res["per_episode"]]
    )
    assert ep["tasks_satisfied"] + ep["deadlines_missed"] == 1


def test_no_filter_really_turns_the_filter_off(trained, tmp_path):
    from splitcbf_env.agents import RandomPolicy, rollout

    for filt in (False, True):
        env = BatchedEnv("paper_s2", action_mode="velocity", backend="exact" if filt else "off")
        history = rollout(env, RandomPolicy(0), seed=0)
        nominal = np.stack([tr.info["u_nominal"] for tr in history[1:]])
        safe = np.stack([tr.info["u_safe"] for tr in history[1:]])
        norm = np.linalg.norm(nominal, axis=-1, keepdims=True)
        clipped = nominal * np.minimum(1.0, 15.0 / norm)
        gaps = np.linalg.norm(safe - clipped, axis=-1)
        assert (gaps.max() < 1e-9) == (not filt)  # off: only the speed disc clips
    model = str(trained / "model.zip")
    argv = ["evaluate", "--scenario", "search", "--policy", model, "--episodes", "1"]
    assert main([*argv, "--no-filter", "--out", str(tmp_path / "off")]) == 0
    off = json.loads((tmp_path / "off" / "evaluation.json").read_text())
    assert off["safety_filter"] is False and off["summary"]["relaxed_steps"]["max"] == 0


def test_sac_trains(tmp_path):
    assert (
        main(
            [
                "train",
                "--scenario",
                "paper_s1",
                "--algo",
                "sac",
                "--timesteps",
                "1500",
                "--num-envs",
                "1",
                "--out",
                str(tmp_path),
                "--quiet",
            ]
        )
        == 0
    )
    res = evaluate("paper_s1", str(tmp_path / "model.zip"), 1, 0)
    assert res["summary"]["deadlines_missed"]["mean"] == 0.0


def test_compare_writes_table_and_figures(trained, tmp_path):
    assert (
        main(
            [
                "compare",
                "--scenario",
                "search",
                "--model",
                str(trained / "model.zip"),
                "--episodes",
                "2",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "comparison.json").read_text())
    assert report["labels"][1] == "learned, no filter"
    assert report["results"][1]["safety_filter"] is False
    for name in ("comparison.png", "learning_curve.png"):
        assert (tmp_path / name).stat().st_size > 5000
