"""``splitcbf train --resume`` (SB3) after the run was killed with SIGKILL.

Only the run that is killed needs a process of its own: the others run ``splitcbf train`` here.
"""

import json
import os
import signal
import subprocess
import sys

import pytest

pytest.importorskip("stable_baselines3")


def _train(capsys, *argv):
    """``splitcbf train --quiet ARGV`` in this process: its exit status and its output."""
    from splitcbf_env.cli import main

    capsys.readouterr()
    status = main(["train", "--quiet", *argv])
    return status, capsys.readouterr()


def test_sb3_resume_after_sigkill(tmp_path, wait_for, capsys):
    from stable_baselines3 import PPO

    out = tmp_path / "run"
    argv = [sys.executable, "-m", "splitcbf_env.training.train", "--scenario", "search"]
    argv += ["--num-envs", "1", "--timesteps", "5120", "--checkpoint-every", "1024"]
    argv += ["--set", "batch_size=256", "--set", "n_epochs=1", "--out", str(out), "--quiet"]
    from splitcbf_env.training.train import latest_sb3_checkpoint

    log = tmp_path / "train.log"
    with log.open("w") as f:
        proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT)
        wait_for(lambda: latest_sb3_checkpoint(out / "checkpoints", "ppo") is not None, proc, log)
        os.kill(proc.pid, signal.SIGKILL)  # maybe while the next checkpoint is being written
        proc.wait()
    latest = latest_sb3_checkpoint(out / "checkpoints", "ppo")
    assert latest is not None and not (out / "model.zip").exists()
    killed_at = PPO.load(latest, device="cpu").num_timesteps
    status, said = _train(capsys, "--out", str(out), "--resume", "--timesteps", "5120")
    assert status == 0, said.err
    config = json.loads((out / "config.json").read_text())
    assert config["resumed_from"] == killed_at and config["num_envs"] == 1
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps >= 5120
    steps = [int(p.stem.split("_")[1]) for p in (out / "checkpoints").glob("ppo_*_steps.zip")]
    assert max(steps) > killed_at
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    assert float(rows[-1].split(",")[0]) >= 5120


@pytest.mark.slow
def test_resume_past_a_cut_checkpoint_counts_on(tmp_path, capsys):
    from stable_baselines3 import PPO

    out = tmp_path / "run"
    status, first = _train(
        capsys,
        "--out",
        str(out),
        "--timesteps",
        "3200",
        "--scenario",
        "paper_s1",
        "--num-envs",
        "1",
        "--set",
        "n_steps=64",
        "--set",
        "batch_size=64",
        "--set",
        "n_epochs=1",
        "--checkpoint-every",
        "1600",
    )
    assert status == 0, first.err
    newest = out / "checkpoints" / "ppo_3200_steps.zip"
    newest.write_bytes(newest.read_bytes()[:2000])  # cut short, as by a power cut
    (out / "model.zip").unlink()
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    kept = [r for r in rows if float(r.split(",")[0]) <= 1600]
    status, resumed = _train(capsys, "--out", str(out), "--timesteps", "4800", "--resume")
    assert status == 0, resumed.err
    said = resumed.out.splitlines()
    assert any(f"{newest} is unreadable" in line for line in said), said
    assert f"resuming {out} from {out / 'checkpoints' / 'ppo_1600_steps.zip'}: 1600" in said[1]
    config = json.loads((out / "config.json").read_text())
    done = PPO.load(out / "model.zip", device="cpu").num_timesteps
    assert config["resumed_from"] == 1600 and config["timesteps_done"] == done >= 4800
    episodes = [float(r.split(",")[2]) for r in (out / "progress.csv").read_text().splitlines()[1:]]
    assert len(episodes) > len(kept) and episodes == sorted(set(episodes))  # counted on
    assert json.loads((out / "run.json").read_text())["complete"] is True


def test_resume_names_a_cut_config(tmp_path, capsys):
    from splitcbf_env.cli import main

    (tmp_path / "config.json").write_text('{"engine": "sb3", "alg')
    assert main(["train", "--out", str(tmp_path), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{tmp_path / 'config.json'} is not valid JSON" in err[0], err
    assert main(["evaluate", "--policy", str(tmp_path)]) == 2
    assert "config.json is not valid JSON" in capsys.readouterr().err
