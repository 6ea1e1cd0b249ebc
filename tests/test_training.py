"""Training and evaluation commands: a short real run, determinism, counts, --no-filter, errors."""

import base64
import csv
import json
import os
import shutil
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from splitcbf_env.cli import main
from splitcbf_env.envs.batched import BatchedEnv
from splitcbf_env.errors import UsageError
from splitcbf_env.training.evaluate import (
    DEFAULT_RANDOMIZE,
    comparison_figure,
    episode_metrics,
    evaluate,
    learning_curve_figure,
    policy_settings,
)
from splitcbf_env.training.search_options import Search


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
                "--checkpoint-every",
                "2048",
                "--set",
                "n_epochs=2",
            ]
        )
        == 0
    )
    return out


def test_a_model_refuses_an_env_with_coverage_memory(trained):
    with pytest.raises(UsageError, match="observations of shape"):
        evaluate("search", str(trained / "model.zip"), 1, 0, quiet=True, search=Search(2))


def test_train_writes_model_config_and_curve(trained):
    config = json.loads((trained / "config.json").read_text())
    assert config["algo"] == "ppo" and config["action_mode"] == "coverage"
    assert config["coverage_memory"] == 0 and config["randomize_targets"] is False
    assert config["hyperparameters"]["n_epochs"] == 2  # --set reached the algorithm
    assert 0 < config["env_share"] < 1
    assert config["scenario"] == "search" and "[[robots]]" in config["scenario_toml"]
    assert (trained / "model.zip").is_file() and (trained / "scenario.toml").is_file()
    assert any((trained / "tb").iterdir())
    # 4096 robot-steps = 2 rollouts of 256 steps x 8 sub-envs: no rounding, 2 checkpoints
    assert config["timesteps"] == config["timesteps_requested"] == 4096
    assert sorted(p.name for p in (trained / "checkpoints").iterdir()) == [
        "ppo_2048_steps.zip",
        "ppo_4096_steps.zip",
    ]
    # 512 steps per copy: one 300-step episode per copy, logged at the second rollout's end
    with (trained / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["timesteps"], r["episodes"], r["window"]) for r in rows] == [
        ("4096.0", "2.0", "2.0")
    ]
    assert config["episodes_finished"] == 2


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


def test_compare_writes_table_and_figures(trained, tmp_path, capsys):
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
                "--quiet",
            ]
        )
        == 0
    )
    assert capsys.readouterr().err == ""  # --quiet: no progress bar
    report = json.loads((tmp_path / "comparison.json").read_text())
    assert report["labels"][1] == "learned, no filter"
    assert report["results"][1]["safety_filter"] is False
    for name in ("comparison.png", "learning_curve.png"):
        assert (tmp_path / name).stat().st_size > 5000
    names = ("comparison.json", "comparison.png", "learning_curve.png")
    assert report["files"] == [str(tmp_path / n) for n in names]
    assert report["learning_curve_skipped"] is None


def test_short_run_rounds_to_whole_rollouts_and_says_so(tmp_path, capsys):
    from stable_baselines3 import PPO

    argv = ["train", "--scenario", "paper_s1", "--timesteps", "3000", "--num-envs", "1"]
    argv += ["--out", str(tmp_path), "--quiet", "--set", "n_steps=64", "--set", "batch_size=64"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    # 64 steps x 5 sub-envs = 320 robot-steps per rollout: 3000 -> 10 rollouts = 3200
    assert "--timesteps 3000 rounded up to 3200" in out and "(10 rollouts)" in out
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["timesteps"] == 3200 and config["timesteps_requested"] == 3000
    assert PPO.load(tmp_path / "model.zip").num_timesteps == 3200  # what really ran
    assert not (tmp_path / "checkpoints").exists()  # default: every 1M robot-steps
    with (tmp_path / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    # 640 steps per robot, episodes end when the task is met: rows while fewer than 50 finished
    episodes = [float(r["episodes"]) for r in rows]
    assert episodes and episodes == [float(r["window"]) for r in rows]
    assert episodes == sorted(set(episodes))  # a row only when new episodes finished
    assert "model.zip, config.json, scenario.toml, progress.csv, tb/" in out


def fails_cleanly(capsys, argv, *needles):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--set", "n_epoch=3"], ["--set n_epoch", "'n_epochs'"]),
        (["--set", "seed=3"], ["--set seed", "--seed"]),
        (["--set", "n_steps"], ["--set", "KEY=JSON"]),
        (["--set", "gamma=x"], ["--set gamma", "not JSON"]),
        (["--set", "batch_size=1"], ["--set", "batch_size"]),
        (["--timesteps", "0"], ["--timesteps"]),
        (["--checkpoint-every", "-1"], ["--checkpoint-every"]),
        (["--algo", "dqn"], ["--algo", "'dqn'"]),
        (["--set", "gamma=NaN"], ["--set gamma=NaN", "not a finite number"]),
        (["--set", "gamma=1.5"], ["--set gamma=1.5", "in (0, 1]"]),
        (["--set", "learning_rate=0"], ["--set learning_rate=0", "> 0"]),
        (["--set", "n_steps=0"], ["--set n_steps=0", ">= 1"]),
        (["--set", 'policy_kwargs={"net_arch": [Infinity]}'], ["--set policy_kwargs", "finite"]),
        (["--engine", "rllib", "--set", "lr=-1e-4"], ["--set lr=-0.0001", "> 0"]),
        (["--algo", "mappo"], ["--algo", "'mappo'", "--engine rllib"]),
        (["--engine", "rllib", "--algo", "sac"], ["--algo", "ppo or mappo"]),
        (
            [
                "--engine",
                "rllib",
                "--algo",
                "mappo",
                "--set",
                'model_config={"vf_share_layers": 1}',
            ],
            ["--set model_config", "vf_share_layers"],
        ),
    ],
)
def test_train_user_errors(capsys, tmp_path, extra, needles):
    fails_cleanly(capsys, ["train", "--out", str(tmp_path), "--quiet", *extra], *needles)


def test_evaluate_and_compare_user_errors(capsys, tmp_path):
    fails_cleanly(capsys, ["evaluate", "--episodes", "0"], "--episodes")
    fails_cleanly(capsys, ["evaluate", "--randomize", "-3"], "--randomize")
    missing = str(tmp_path / "nothing" / "model.zip")
    fails_cleanly(capsys, ["compare", "--model", missing], "--model", "does not exist")
    fails_cleanly(capsys, ["compare"], "--model")


def test_one_episode_has_no_nan_and_a_short_label(trained, tmp_path, capsys):
    model = str(trained / "model.zip")
    argv = ["evaluate", "--scenario", "search", "--policy", model, "--episodes", "1"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    table = out.replace(str(tmp_path), "")
    assert "nan" not in table and "n=1 episode: no confidence interval" in table
    row = out.splitlines()[1]
    assert row.startswith(f"{trained.name}/model.zip ")  # the folder, not a path cut from the left
    text = (tmp_path / "evaluation.json").read_text()
    assert "NaN" not in text and json.loads(text)["summary"]["energy"]["ci95"] is None


def test_compare_without_a_learning_curve_says_why(trained, tmp_path, capsys):
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    for name in ("model.zip", "config.json"):
        shutil.copy(trained / name, model_dir / name)
    (model_dir / "progress.csv").write_text("timesteps,wall_s\n")  # no episode finished
    out = tmp_path / "cmp"
    argv = ["compare", "--scenario", "search", "--model", str(model_dir / "model.zip")]
    assert main([*argv, "--episodes", "1", "--out", str(out)]) == 0
    printed, err = capsys.readouterr()
    for label in ("model/model.zip (no filter)", "cbf", "random"):
        assert f"{label}: 100%" in err  # one progress bar per policy
    assert "no learning_curve.png" in printed and "has no rows" in printed
    report = json.loads((out / "comparison.json").read_text())
    assert report["files"] == [str(out / "comparison.json"), str(out / "comparison.png")]
    assert f"wrote {out / 'comparison.json'}, {out / 'comparison.png'}" in printed
    assert not (out / "learning_curve.png").exists()


def test_evaluate_policy_errors_are_named(trained, tmp_path, capsys):
    import shutil

    fails_cleanly(capsys, ["evaluate", "--policy", "nerest"], "did you mean 'nearest'")
    (tmp_path / "lonely").mkdir()
    lonely = shutil.copy(trained / "model.zip", tmp_path / "lonely" / "model.zip")
    fails_cleanly(capsys, ["evaluate", "--policy", str(lonely)], "no config.json")
    model = str(trained / "model.zip")
    fails_cleanly(
        capsys,
        ["evaluate", "--policy", model, "--scenario", "paper_s1", "--episodes", "1"],
        "trained on scenario 'search'",
    )


class _Marks:
    """Pickled, creates the folder ``path`` when unpickled (a model file's code runs)."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (os.mkdir, (self.path,))


def _poisoned_copy(trained, folder, key, marker):
    """A copy of the trained run whose model.zip's ``data[key]`` is a marking pickle."""
    import cloudpickle

    shutil.copytree(trained, folder, ignore=shutil.ignore_patterns("tb", "checkpoints"))
    with zipfile.ZipFile(trained / "model.zip") as src:
        files = {name: src.read(name) for name in src.namelist()}
    data = json.loads(files["data"])
    payload = base64.b64encode(cloudpickle.dumps(_Marks(marker))).decode()
    data[key] = {":type:": "<class 'function'>", ":serialized:": payload}
    files["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(folder / "model.zip", "w") as dst:
        for name, content in files.items():
            dst.writestr(name, content)
    return folder / "model.zip"


def test_a_model_file_runs_no_pickle_unless_trusted(trained, tmp_path, capsys):
    from stable_baselines3 import PPO

    from splitcbf_env.training.sb3_policy import SB3Policy

    marker = tmp_path / "payload_ran"
    model = _poisoned_copy(trained, tmp_path / "poisoned", "lr_schedule", marker)
    argv = ["evaluate", "--policy", str(model), "--episodes", "1", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "safe")]) == 0
    assert not marker.exists()  # the weights and the JSON settings only
    obs = np.random.default_rng(0).uniform(-1, 1, (2, 4, 53)).astype(np.float32)
    expected = PPO.load(trained / "model.zip", device="cpu").predict(
        obs.reshape(-1, 53), deterministic=True
    )[0]
    np.testing.assert_array_equal(SB3Policy(model)(obs, {}).reshape(-1, 2), expected)
    assert main([*argv, "--trust-model", "--out", str(tmp_path / "trusted")]) == 0
    assert marker.exists()  # SB3's own load ran it: the test above could fail
    marker.rmdir()
    pickled = _poisoned_copy(trained, tmp_path / "pickled", "policy_kwargs", marker)
    fails_cleanly(
        capsys,
        ["evaluate", "--policy", str(pickled), "--episodes", "1"],
        str(pickled),
        "policy_kwargs are pickled",
        "--trust-model",
    )
    assert not marker.exists()


def test_every_policy_gets_the_same_default_start_radius(trained, tmp_path, capsys):
    model = str(trained / "model.zip")
    assert policy_settings("cbf")[2] == policy_settings(model)[2] == DEFAULT_RANDOMIZE == 30.0
    argv = ["evaluate", "--policy", "cbf", "--scenario", "search", "--episodes", "2", "--quiet"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "evaluation.json").read_text())
    assert res["randomize"] == 30.0 and res["per_episode"][0] != res["per_episode"][1]
    other = tmp_path / "other"
    shutil.copytree(trained, other, ignore=shutil.ignore_patterns("tb", "checkpoints"))
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**config, "randomize": 10.0}))
    capsys.readouterr()
    assert policy_settings(str(other))[2] == 30.0
    assert "trained with --randomize 10; evaluating with the default 30" in capsys.readouterr().err


def test_a_model_refuses_another_action_mode(trained, capsys):
    model = str(trained / "model.zip")
    fails_cleanly(
        capsys,
        ["evaluate", "--policy", model, "--action-mode", "velocity"],
        "--action-mode: velocity",
        "trained in coverage mode",
    )
    assert policy_settings(model, None, "coverage")[1] == "coverage"


def test_progress_goes_to_stderr_unless_quiet(tmp_path, capsys):
    argv = ["evaluate", "--policy", "cbf", "--scenario", "paper_s1", "--episodes", "2"]
    assert main([*argv, "--out", str(tmp_path / "quiet"), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert main([*argv, "--out", str(tmp_path / "bar")]) == 0
    err = capsys.readouterr().err
    assert "cbf" in err and "2/2" in err and "episode" in err


def test_comparison_bars_stop_at_zero_and_the_curve_states_its_window(tmp_path):
    from matplotlib.container import ErrorbarContainer

    from splitcbf_env.training.curve import curve_row, write_curve

    def stat(mean, ci):
        return {"mean": mean, "ci95": ci, "min": 0.0, "max": 2 * mean}

    keys = ("targets_detected", "deadlines_missed", "collisions")
    results = [
        {"scenario": "search", "episodes": 3, "summary": dict.fromkeys(keys, stat(m, 0.9))}
        for m in (0.2, 2.0)
    ]
    fig = comparison_figure(["a", "b"], results)
    for ax in fig.axes:
        errorbar = next(c for c in ax.containers if isinstance(c, ErrorbarContainer))  # 95% CI
        lows = [seg[:, 1].min() for seg in errorbar.lines[2][0].get_segments()]
        np.testing.assert_allclose(lows, [0.0, 1.1])  # 0.2 - 0.9 is cut at 0; 2.0 - 0.9 is not
    episodes = [
        {"return": 1.0, "targets": float(i), "missed": 0.0, "collisions": 0.0} for i in range(60)
    ]
    rows = [curve_row(100 * n, 1.0, n, episodes[:n]) for n in (8, 16, 60)]
    write_curve(tmp_path / "progress.csv", rows)
    title = learning_curve_figure(tmp_path / "progress.csv", 2.0).axes[0].get_title()
    assert "mean of up to the last 50 episodes" in title


@pytest.mark.parametrize("command", ["evaluate", "compare", "sweep"])
def test_help_says_that_loading_a_model_is_loading_code(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "Loading a model is loading code" in out and "--trust-model" in out
    assert "never the current folder" in out


def test_coverage_reward_option_is_recorded_and_resumed(tmp_path, capsys):
    from splitcbf_env.core.rewards import RewardConfig
    from splitcbf_env.training.train import build_parser, resume_settings

    argv = ["--coverage-reward", "0.05", "--robot-reward", "--target-reward", "3"]
    search = Search.of(build_parser().parse_args(argv))
    assert search.env_options()["reward"] == RewardConfig(target=3.0, coverage=0.05, team=False)
    assert Search.of(build_parser().parse_args([])).env_options()["reward"] == RewardConfig()
    config = {"algo": "ppo", "seed": 0, "action_mode": "velocity", "randomize": 30.0}
    config |= {"num_envs": 1, "hyperparameters": {}, **search.config()}
    (tmp_path / "config.json").write_text(json.dumps(config))
    args = build_parser().parse_args(["--resume"])
    resume_settings(args, tmp_path)
    assert Search.of(args) == search
    for flag in ("--coverage-reward", "--target-reward"):
        assert main(["train", flag, "-1"]) == 2
        assert flag in capsys.readouterr().err


def test_init_from_copies_the_weights_and_refuses_what_does_not_fit(trained, tmp_path, capsys):
    import torch
    from stable_baselines3 import PPO

    from splitcbf_env.envs.vec_env import make_vec_env
    from splitcbf_env.training.train import warm_start

    earlier = PPO.load(trained / "model.zip", device="cpu").policy.state_dict()
    fresh = PPO("MlpPolicy", make_vec_env("search", 1), seed=1, device="cpu", use_sde=True)
    key = "action_net.weight"
    assert not torch.equal(fresh.policy.state_dict()[key], earlier[key])  # the check can fail
    warm_start(fresh, trained)  # a run folder: its model.zip
    for name, tensor in fresh.policy.state_dict().items():
        assert torch.equal(tensor, earlier[name]), name
    # through the command: recorded in config.json, taken back by --resume
    out = tmp_path / "warm"
    argv = ["train", "--scenario", "search", "--timesteps", "512", "--num-envs", "1"]
    argv += ["--set", "n_steps=128", "--set", "batch_size=128", "--quiet"]
    assert main([*argv, "--init-from", str(trained), "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["init_from"] == str(trained)
    from splitcbf_env.training.train import build_parser, resume_settings

    args = build_parser().parse_args(["--resume"])
    resume_settings(args, out)
    assert args.init_from == trained
    # other observations, another network, not a model, another engine: named, nothing trained
    memory = ["--coverage-memory", "4", "--out", str(tmp_path / "m")]
    fails_cleanly(
        capsys, [*argv, "--init-from", str(trained), *memory], "--init-from", "observation space"
    )
    wide = ["--set", 'policy_kwargs={"net_arch": [8]}', "--out", str(tmp_path / "w")]
    fails_cleanly(capsys, [*argv, "--init-from", str(trained), *wide], "do not fit")
    (tmp_path / "junk.zip").write_text("no zip")
    junk = ["--init-from", str(tmp_path / "junk.zip"), "--out", str(tmp_path / "j")]
    fails_cleanly(capsys, [*argv, *junk], "--init-from", "not an SB3 model file")
    rllib = ["--engine", "rllib", "--init-from", str(trained), "--out", str(tmp_path / "r")]
    fails_cleanly(capsys, [*argv, *rllib], "--init-from", "SB3 runs only")
