"""Train a shared policy with stable-baselines3 through the safety filter.

``splitcbf train`` and ``python -m training.train`` (from the repository root) run :func:`main`.
The vectorized env (every robot of every copy a sub-env, parameter sharing) runs in ``coverage``
action mode by default: the policy proposes the coverage term and the filter keeps deadlines,
collisions and connectivity. Starts are randomized at every reset (``--randomize``).

Writes into ``--out``: ``model.zip``, ``config.json`` (the resolved configuration, scenario TOML
included), ``scenario.toml``, ``progress.csv`` (the learning curve: per rollout the mean episode
return, targets detected, deadlines missed and collisions of the last 50 finished episodes),
``checkpoints/`` and TensorBoard logs in ``tb/``. ``config.json`` also records the wall time and
the share of it spent inside the env (``env_share``).

``--engine rllib`` trains with RLlib PPO on Ray instead (:mod:`.rllib_train`, the same outputs);
``--resume`` continues a killed run of either engine from the latest checkpoint in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from tqdm import tqdm

from splitcbf_env.config import load_scenario, scenario_to_toml
from splitcbf_env.envs.vec_env import SplitCBFVecEnv

from .curve import EpisodeTally, curve_row, read_curve, write_curve

__all__ = ["build_parser", "main", "train"]

ALGOS = {"ppo": PPO, "sac": SAC}


class _Progress(BaseCallback):
    """tqdm progress bar plus the learning curve: episode statistics per rollout, to CSV."""

    def __init__(self, total: int, path: Path, robots: int, quiet: bool, done: int = 0) -> None:
        super().__init__()
        self.bar = tqdm(total=total, initial=done, unit="step", disable=quiet)
        self.path, self.robots = path, robots
        self.rows = read_curve(path, done)  # a resumed run keeps the curve up to its checkpoint
        self.window: list[dict[str, float]] = []
        self.start = time.perf_counter() - (self.rows[-1]["wall_s"] if self.rows else 0.0)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        infos, dones = self.locals["infos"], self.locals["dones"]
        for k in np.flatnonzero(dones)[:: self.robots]:
            self.window.append(dict(infos[k]["splitcbf_episode"]))
        return True

    def _on_rollout_end(self) -> None:
        if not self.window:
            return
        wall = time.perf_counter() - self.start
        self.rows.append(curve_row(self.num_timesteps, wall, len(self.window), self.window))
        write_curve(self.path, self.rows)

    def _on_training_end(self) -> None:
        self.bar.close()


class EpisodeStats(SplitCBFVecEnv):
    """The vec env plus per-copy episode statistics at episode ends (in robot 0's info)."""

    env_seconds = 0.0  # wall time spent inside the env (reset and step), for the env share

    def reset(self) -> np.ndarray:
        """Reset and clear the running statistics."""
        start = time.perf_counter()
        self._tally = EpisodeTally(self.copies)
        obs = super().reset()
        self.env_seconds += time.perf_counter() - start
        return obs

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Accumulate team return and collisions; report them with targets and misses."""
        start = time.perf_counter()
        obs, rew, dones, infos = super().step_wait()
        assert self.last is not None
        for e, stats in self._tally.add(self.last):
            infos[e * self.n]["splitcbf_episode"] = stats
            # SB3's Monitor convention, so rollout/ep_rew_mean reaches TensorBoard
            infos[e * self.n]["episode"] = {
                "r": stats["return"],
                "l": int(stats["length"]),
                "t": 0.0,
            }
        self.env_seconds += time.perf_counter() - start
        return obs, rew, dones, infos


def train(
    scenario: str,
    algo: str,
    timesteps: int,
    num_envs: int,
    seed: int,
    out: Path,
    action_mode: str = "coverage",
    randomize: float = 30.0,
    quiet: bool = False,
    *,
    resume: bool = False,
    checkpoint_every: int | None = None,
    **hyper: Any,
) -> Path:
    """Train and save; return the model path (see module docstring for the outputs).

    ``resume`` continues from the latest checkpoint in ``out/checkpoints`` (if any) up to
    ``timesteps`` in all (weights, optimizer and step count; SAC's replay buffer is not kept, it
    refills); checkpoints are written every ``checkpoint_every`` robot-steps (default: five per
    run).
    """
    import torch

    torch.manual_seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario(scenario)
    venv = EpisodeStats(sc, num_envs, action_mode=action_mode, randomize=randomize)
    all_defaults: dict[str, dict[str, Any]] = {
        "ppo": {
            "n_steps": 256,
            "batch_size": 2048,
            "n_epochs": 5,
            "learning_rate": 3e-4,
            "gamma": 0.995,
            "use_sde": True,
            "sde_sample_freq": 16,
        },
        "sac": {"learning_starts": 1000, "batch_size": 256, "train_freq": 1, "gradient_steps": 1},
    }
    params = {**all_defaults[algo], **hyper}
    model = ALGOS[algo](
        "MlpPolicy",
        venv,
        seed=seed,
        device="cpu",
        verbose=0,
        tensorboard_log=str(out / "tb"),
        **params,
    )
    start_from = latest_sb3_checkpoint(out / "checkpoints", algo) if resume else None
    if start_from is not None:
        loader: Any = ALGOS[algo]
        model = loader.load(start_from, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
    done = model.num_timesteps
    config: dict[str, Any] = {
        "scenario": sc.name,
        "scenario_toml": scenario_to_toml(sc),
        "algo": algo,
        "timesteps": timesteps,
        "num_envs": num_envs,
        "seed": seed,
        "action_mode": action_mode,
        "randomize": randomize,
        "hyperparameters": params,
        "robots": venv.n,
        "engine": "sb3",
        "checkpoint_every": checkpoint_every,
        "resumed_from": done if start_from is not None else None,
    }
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    (out / "scenario.toml").write_text(config["scenario_toml"])
    progress = _Progress(timesteps, out / "progress.csv", venv.n, quiet, done)
    checkpoints = _AtomicCheckpoints(
        max((checkpoint_every or timesteps // 5) // venv.num_envs, 1),
        str(out / "checkpoints"),
        name_prefix=algo,
    )
    start = time.perf_counter()
    model.learn(
        total_timesteps=max(timesteps - done, 0),
        callback=CallbackList([progress, checkpoints]),
        reset_num_timesteps=start_from is None,
    )
    config["wall_s"] = time.perf_counter() - start
    config["env_s"] = venv.env_seconds
    config["env_share"] = venv.env_seconds / config["wall_s"]
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    model.save(out / "model.zip")
    return out / "model.zip"


class _AtomicCheckpoints(CheckpointCallback):
    """SB3's checkpoints, each written under a temporary name and renamed when complete."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            path = Path(self._checkpoint_path(extension="zip"))
            partial = path.with_name(f".partial_{path.name}")
            self.model.save(partial)
            os.replace(partial, path)  # a kill never leaves a partial checkpoint
        return True


def latest_sb3_checkpoint(folder: Path, algo: str) -> Path | None:
    """The newest checkpoint ``{algo}_{steps}_steps.zip`` in ``folder`` (or None)."""
    found = [
        (int(p.stem.split("_")[-2]), p)
        for p in folder.glob(f"{algo}_*_steps.zip")
        if p.stem.split("_")[-2].isdigit()
    ]
    return max(found)[1] if found else None


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf train``."""
    p = parser or argparse.ArgumentParser(prog="splitcbf train", description=__doc__)
    p.add_argument("--scenario", default="search", help="built-in name or TOML file")
    p.add_argument("--algo", choices=sorted(ALGOS), default="ppo")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="robot-steps (SB3 count)")
    p.add_argument("--num-envs", type=int, default=32, help="scenario copies (x robots)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="default runs/train/<scenario>")
    p.add_argument("--action-mode", choices=("coverage", "velocity"), default="coverage")
    p.add_argument("--randomize", type=float, default=30.0, help="start perturbation radius")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override an algorithm hyperparameter, e.g. --set n_epochs=10 "
        "--set 'policy_kwargs={\"net_arch\": [128, 128]}'",
    )
    p.add_argument("--quiet", action="store_true")
    add_scale_args(p)
    return p


def add_scale_args(p: argparse.ArgumentParser) -> None:
    """The engine, Ray and checkpoint arguments of ``splitcbf train``."""
    p.add_argument(
        "--engine",
        choices=("sb3", "rllib"),
        default="sb3",
        help="sb3: stable-baselines3 in this process; rllib: RLlib PPO on Ray (the rllib extra)",
    )
    p.add_argument(
        "--num-env-runners",
        type=int,
        default=0,
        metavar="K",
        help="rllib: Ray actors that sample (0: sample in this process)",
    )
    p.add_argument(
        "--envs-per-runner",
        type=int,
        default=16,
        metavar="E",
        help="rllib: scenario copies per runner, stepped as one batch",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="rllib: a running Ray cluster (default: start Ray here)",
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        metavar="T",
        help="rllib: torch threads of this process (learner; sampling with 0 runners)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="STEPS",
        help="robot-steps between checkpoints in OUT/checkpoints (default: 5 per run)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue OUT's run (its config.json settings) from its latest checkpoint",
    )


def resume_settings(args: argparse.Namespace, out: Path) -> None:
    """Take a resumed run's settings from ``out/config.json`` (only ``--timesteps`` is new)."""
    config_file = out / "config.json"
    if not config_file.is_file():
        print(f"--resume: {config_file} does not exist; starting a new run")
        return
    config = json.loads(config_file.read_text())
    args.engine = config.get("engine", "sb3")
    args.scenario = str(out / "scenario.toml")
    for key in ("algo", "seed", "action_mode", "randomize"):
        setattr(args, key, config[key])
    args.checkpoint_every = config.get("checkpoint_every")
    args.set = [f"{k}={json.dumps(v)}" for k, v in config["hyperparameters"].items()]
    if args.engine == "sb3":
        args.num_envs = config["num_envs"]
    else:
        args.num_env_runners = config["num_env_runners"]
        args.envs_per_runner = config["envs_per_runner"]
        args.torch_threads = config.get("torch_threads", 1)


def _overrides(pairs: list[str]) -> dict[str, Any]:
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set expects KEY=JSON, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            raise SystemExit(f"--set {key}: value is not JSON: {value!r}") from None
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point (``python -m training.train``)."""
    args = build_parser().parse_args(argv)
    return run(args)


def run(args: argparse.Namespace) -> int:
    """Run a parsed ``train`` command."""
    out = args.out or Path("runs") / "train" / load_scenario(args.scenario).name
    if args.resume:
        resume_settings(args, out)
    if args.engine == "rllib":
        from .rllib_train import run_rllib

        return run_rllib(args, out, _overrides(args.set))
    path = train(
        args.scenario,
        args.algo,
        args.timesteps,
        args.num_envs,
        args.seed,
        out,
        args.action_mode,
        args.randomize,
        args.quiet,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        **_overrides(args.set),
    )
    print(f"saved {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
