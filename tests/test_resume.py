"""``splitcbf train --resume`` (SB3) after the run was killed with SIGKILL."""

import json
import os
import signal
import subprocess
import sys

import pytest

pytest.importorskip("stable_baselines3")


def test_sb3_resume_after_sigkill(tmp_path, wait_for):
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
    resume = [sys.executable, "-m", "splitcbf_env.training.train", "--out", str(out), "--resume"]
    subprocess.run([*resume, "--timesteps", "5120", "--quiet"], check=True, capture_output=True)
    config = json.loads((out / "config.json").read_text())
    assert config["resumed_from"] == killed_at and config["num_envs"] == 1
    assert PPO.load(out / "model.zip", device="cpu").num_timesteps >= 5120
    steps = [int(p.stem.split("_")[1]) for p in (out / "checkpoints").glob("ppo_*_steps.zip")]
    assert max(steps) > killed_at
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    assert float(rows[-1].split(",")[0]) >= 5120
