"""Train a shared policy with stable-baselines3 through the safety filter.

``splitcbf train`` and ``python -m training.train`` (from the repository root) run :func:`main`.
The vectorized env (every robot of every copy a sub-env, parameter sharing) runs in ``coverage``
action mode by default: the policy proposes the coverage term and the filter keeps deadlines,
collisions and connectivity. Starts are randomized at every reset (``--randomize``).

SB3 collects whole rollouts (PPO: ``n_steps`` x sub-envs robot-steps; SAC: ``train_freq`` x
sub-envs), so ``timesteps`` is rounded up to a whole number of them and the rounding is reported.

Writes into ``--out``: ``model.zip``, ``config.json`` (the resolved configuration, scenario TOML
included), ``scenario.toml``, ``progress.csv`` (the learning curve: a row at every rollout end at
which episodes have finished since the last row, with the mean episode return, targets detected,
deadlines missed and collisions of the last 50 finished episodes, or of all of them while fewer
have finished), ``checkpoints/`` (every ``--checkpoint-every`` robot-steps) and TensorBoard logs
in ``tb/``. ``config.json`` also records the wall time and the share of it spent inside the env
(``env_share``).

``--engine rllib`` trains with RLlib PPO on Ray instead (:mod:`.rllib_train`, the same outputs);
``--resume`` continues a killed run of either engine from the latest checkpoint in ``--out``.
"""

from __future__ import annotations

import argparse
import difflib
import inspect
import json
import math
import pickle
import sys
import time
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit
from tqdm import tqdm

from splitcbf_env.config import check_randomize, load_scenario, scenario_to_toml
from splitcbf_env.envs.vec_env import SplitCBFVecEnv
from splitcbf_env.errors import (
    UsageError,
    checked_float,
    non_negative_int,
    positive_int,
    scenario_name,
    seed_below,
)
from splitcbf_env.outputs import (
    RunFolder,
    add_out_args,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    read_json,
)

from .curve import EpisodeTally, curve_row, read_curve, write_curve
from .search_options import NO_SEARCH, Search, add_search_args

__all__ = ["build_parser", "check_hyperparameters", "check_values", "main", "train"]

ALGOS = {"ppo": PPO, "sac": SAC}
OUTPUTS = (
    "model.zip",
    "config.json",
    "scenario.toml",
    "progress.csv",
    "tb/",
    "checkpoints/",
    "run.json",
)
_UNREADABLE = (
    AssertionError,
    EOFError,
    KeyError,
    OSError,
    RuntimeError,
    ValueError,
    pickle.UnpicklingError,
    zipfile.BadZipFile,
)
"""What loading a checkpoint cut short by a kill raises (SB3 asserts on a truncated zip)."""
# constructor arguments that `train` sets itself, and the flag that sets each
_OWN_ARGS = {
    "policy": None,
    "env": "--scenario/--num-envs",
    "seed": "--seed",
    "device": None,
    "verbose": None,
    "tensorboard_log": None,
    "_init_setup_model": None,
}


_RANGES: dict[str, tuple[str, Callable[[float], bool]]] = {
    # key (SB3 and RLlib names) -> (the range as written, whether a value lies in it)
    **dict.fromkeys(("gamma", "tau"), ("in (0, 1]", lambda x: 0 < x <= 1)),
    **dict.fromkeys(("gae_lambda", "lambda_"), ("in [0, 1]", lambda x: 0 <= x <= 1)),
    **dict.fromkeys(
        ("learning_rate", "lr", "clip_range", "clip_param", "max_grad_norm", "grad_clip"),
        ("> 0", lambda x: x > 0),
    ),
    **dict.fromkeys(
        ("ent_coef", "vf_coef", "vf_loss_coeff", "learning_starts"), (">= 0", lambda x: x >= 0)
    ),
    **dict.fromkeys(
        ("n_steps", "batch_size", "n_epochs", "num_epochs", "minibatch_size", "buffer_size"),
        (">= 1", lambda x: x >= 1),
    ),
}
"""The ranges of the numeric hyperparameters that have one (a value outside is refused)."""


def _numbers(value: Any) -> list[float]:
    """Every number in a JSON value (nested lists and objects included; booleans are not)."""
    if isinstance(value, dict):
        return [x for v in value.values() for x in _numbers(v)]
    if isinstance(value, list):
        return [x for v in value for x in _numbers(v)]
    return [float(value)] if isinstance(value, int | float) and not isinstance(value, bool) else []


def check_values(hyper: dict[str, Any]) -> None:
    """Raise :class:`UsageError` for a non-finite number or a number out of its key's range.

    Every number (nested ones included) must be finite, and a number set for a key of
    :data:`_RANGES` must lie in its range (``gamma`` in (0, 1], ``learning_rate`` > 0, ...);
    a string (SAC's ``ent_coef="auto"``) or ``null`` is left to the algorithm.
    """
    for key, value in hyper.items():
        numbers = _numbers(value)
        if not all(math.isfinite(x) for x in numbers):
            raise UsageError(f"--set {key}={json.dumps(value)}: not a finite number")
        if key in _RANGES and numbers == [value] and not _RANGES[key][1](value):
            raise UsageError(f"--set {key}={json.dumps(value)}: must be {_RANGES[key][0]}")


class _Progress(BaseCallback):
    """tqdm progress bar plus the learning curve (:mod:`.curve`), to CSV.

    A row is written at every rollout end after which episodes have finished since the last
    row; the file always has its header. A resumed run keeps the rows up to its checkpoint and
    counts its episodes on from theirs.
    """

    def __init__(self, total: int, path: Path, robots: int, quiet: bool, done: int = 0) -> None:
        super().__init__()
        self.bar = tqdm(total=total, initial=done, unit="step", disable=quiet)
        self.path, self.robots = path, robots
        self.rows = read_curve(path, done)
        self.before = int(self.rows[-1]["episodes"]) if self.rows else 0  # of the earlier run
        self.episodes: list[dict[str, float]] = []
        self.start = time.perf_counter() - (self.rows[-1]["wall_s"] if self.rows else 0.0)
        write_curve(self.path, self.rows)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        infos, dones = self.locals["infos"], self.locals["dones"]
        for k in np.flatnonzero(dones)[:: self.robots]:
            self.episodes.append(dict(infos[k]["splitcbf_episode"]))
        return True

    def _on_rollout_end(self) -> None:
        logged = int(self.rows[-1]["episodes"]) if self.rows else 0
        if not self.episodes or self.finished == logged:
            return  # no episode finished since the last row
        wall = time.perf_counter() - self.start
        self.rows.append(curve_row(self.num_timesteps, wall, self.finished, self.episodes))
        write_curve(self.path, self.rows)

    @property
    def finished(self) -> int:
        """Episodes finished, the earlier run's (before a resume) included."""
        return self.before + len(self.episodes)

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


def check_hyperparameters(algo: str, hyper: dict[str, Any]) -> None:
    """Raise :class:`UsageError` for a key that ``algo``'s constructor does not take.

    The message names the key and the closest valid names (``n_epoch`` -> ``n_epochs``); the
    values are checked by :func:`check_values`.
    """
    if algo not in ALGOS:
        hint = " (mappo trains with --engine rllib)" if algo == "mappo" else ""
        raise UsageError(
            f"argument --algo: unknown algorithm {algo!r} for sb3; choose from {sorted(ALGOS)}"
            + hint
        )
    valid = list(inspect.signature(ALGOS[algo]).parameters)
    for key in hyper:
        if key in _OWN_ARGS:
            how = _OWN_ARGS[key]
            hint = f"use {how}" if how else "splitcbf train sets it"
            raise UsageError(f"--set {key}: not a settable hyperparameter ({hint})")
        if key not in valid:
            close = difflib.get_close_matches(key, [k for k in valid if k not in _OWN_ARGS])
            hint = f"; did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
            raise UsageError(
                f"--set {key}: {algo.upper()} has no hyperparameter {key!r}{hint} "
                f"(valid: {', '.join(k for k in valid if k not in _OWN_ARGS)})"
            )
    check_values(hyper)


def _collection_unit(model: BaseAlgorithm, sub_envs: int) -> tuple[int, int]:
    """Robot-steps SB3 collects between two checks of the step budget, and the steps per env."""
    if isinstance(model, OnPolicyAlgorithm):
        steps = model.n_steps
    else:
        freq = model.train_freq  # type: ignore[attr-defined]
        steps = freq.frequency if freq.unit == TrainFrequencyUnit.STEP else 1
    return steps * sub_envs, steps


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
    checkpoint_every: int = 1_000_000,
    search: Search = NO_SEARCH,
    init_from: Path | None = None,
    **hyper: Any,
) -> Path:
    """Train and save; return the model path (see module docstring for the outputs).

    ``timesteps`` (robot-steps) is rounded up to whole rollouts (printed, and recorded in
    ``config.json`` next to the request); ``resume`` continues from the latest readable
    checkpoint in ``out/checkpoints`` (if any) up to that total (weights, optimizer and step
    count; SAC's replay buffer is not kept, it refills); every file is written atomically
    (:mod:`splitcbf_env.outputs`); a checkpoint is saved every ``checkpoint_every`` robot-steps
    (0: none); ``search``: coverage memory and random target layouts; ``init_from``: a run
    folder or SB3 model file whose policy weights a new run starts from (:func:`warm_start`;
    a resumed run's checkpoint comes first); ``hyper`` overrides the algorithm's constructor
    arguments (:func:`check_hyperparameters`).
    """
    import torch

    check_hyperparameters(algo, hyper)
    for name, value, low in (
        ("timesteps", timesteps, 1),
        ("num_envs", num_envs, 1),
        ("checkpoint_every", checkpoint_every, 0),
    ):
        if value < low:
            raise UsageError(f"{name} must be >= {low}, got {value}")
    torch.manual_seed(seed)
    sc = load_scenario(scenario)
    venv = EpisodeStats(
        sc, num_envs, action_mode=action_mode, randomize=randomize, **search.env_options()
    )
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
    try:
        model = ALGOS[algo](
            "MlpPolicy",
            venv,
            seed=seed,
            device="cpu",
            verbose=0,
            tensorboard_log=str(out / "tb"),
            **params,
        )
    except (TypeError, ValueError, AssertionError) as exc:
        reason = " ".join(str(exc).split())
        raise UsageError(f"--set: {algo.upper()} rejected the hyperparameters: {reason}") from None
    unit, steps = _collection_unit(model, venv.num_envs)
    total = math.ceil(timesteps / unit) * unit
    if total != timesteps:
        count = total // unit
        print(
            f"--timesteps {timesteps} rounded up to {total}: {algo.upper()} collects whole "
            f"rollouts of {steps} steps x {venv.num_envs} sub-envs ({count} rollout"
            f"{'' if count == 1 else 's'})"
        )
    out.mkdir(parents=True, exist_ok=True)
    start_from = None
    for checkpoint in sb3_checkpoints(out / "checkpoints", algo) if resume else []:
        loader: Any = ALGOS[algo]
        try:
            model = loader.load(checkpoint, env=venv, device="cpu", tensorboard_log=str(out / "tb"))
        except _UNREADABLE as exc:
            print(
                f"--resume: {checkpoint} is unreadable ({type(exc).__name__}); trying an older one"
            )
            continue
        start_from = checkpoint
        break
    if init_from is not None and start_from is None:
        warm_start(model, init_from)
    done = model.num_timesteps
    if resume:
        where = "the beginning (no readable checkpoint)" if start_from is None else start_from
        print(f"resuming {out} from {where}: {done} robot-steps done, training to {total}")
    config: dict[str, Any] = {
        "scenario": sc.name,
        "scenario_toml": scenario_to_toml(sc),
        "engine": "sb3",
        "algo": algo,
        "timesteps": total,
        "timesteps_requested": timesteps,
        "checkpoint_every": checkpoint_every,
        "num_envs": num_envs,
        "seed": seed,
        "action_mode": action_mode,
        "randomize": randomize,
        **search.config(),
        "hyperparameters": params,
        "robots": venv.n,
        "resumed_from": done if start_from is not None else None,
        "init_from": None if init_from is None else str(init_from),
    }
    atomic_write_json(out / "config.json", config)
    atomic_write_text(out / "scenario.toml", config["scenario_toml"])
    progress = _Progress(total, out / "progress.csv", venv.n, quiet, done)
    callbacks: list[BaseCallback] = [progress]
    if 0 < checkpoint_every <= total:
        every = max(checkpoint_every // venv.num_envs, 1)
        callbacks.append(_AtomicCheckpoints(every, str(out / "checkpoints"), name_prefix=algo))
    start = time.perf_counter()
    model.learn(
        total_timesteps=max(total - done, 0),
        callback=CallbackList(callbacks),
        reset_num_timesteps=start_from is None,
    )
    config["wall_s"] = time.perf_counter() - start
    config["env_s"] = venv.env_seconds
    config["env_share"] = venv.env_seconds / config["wall_s"]
    config["episodes_finished"] = progress.finished
    config["timesteps_done"] = model.num_timesteps
    atomic_write_json(out / "config.json", config)
    with atomic_path(out / "model.zip") as tmp:
        model.save(tmp)
    if not progress.rows:
        print(
            f"no learning curve: no episode finished in {total // venv.num_envs} steps per "
            f"sub-env (an episode of {sc.name} lasts up to {sc.steps} steps); progress.csv has "
            "only its header"
        )
    return out / "model.zip"


def warm_start(model: BaseAlgorithm, path: Path) -> None:
    """Give ``model``'s policy the weights of the SB3 model ``path`` (a file, or a run folder's
    ``model.zip``), unpickling nothing; the optimizer and the step count start afresh.

    Raises :class:`~splitcbf_env.errors.UsageError` naming ``--init-from`` when the file is no
    SB3 model, its observation or action shape differs from this run's (other observation
    options or scenario), or its weights do not fit this run's policy (another algorithm or
    network).
    """
    from .sb3_policy import one_line, sb3_archive

    file = path / "model.zip" if path.is_dir() else path
    data, state = sb3_archive(file, "--init-from")
    for key, space in (
        ("observation_space", model.observation_space),
        ("action_space", model.action_space),
    ):
        entry = data.get(key)
        shape = tuple(entry["_shape"]) if isinstance(entry, dict) and "_shape" in entry else None
        if shape != space.shape:
            raise UsageError(
                f"--init-from {file}: its {key.replace('_', ' ')} has shape {shape}, this run's "
                f"{space.shape} (train with the same scenario and observation options)"
            )
    try:
        model.policy.load_state_dict(state)
    except RuntimeError as exc:
        raise UsageError(
            f"--init-from {file}: its weights do not fit this run's policy ({one_line(exc)})"
        ) from None


class _AtomicCheckpoints(CheckpointCallback):
    """SB3's checkpoints, each written under a temporary name and renamed when complete."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            with atomic_path(Path(self._checkpoint_path(extension="zip"))) as tmp:
                self.model.save(tmp)  # a kill never leaves a partial checkpoint
        return True


def sb3_checkpoints(folder: Path, algo: str) -> list[Path]:
    """The checkpoints ``{algo}_{steps}_steps.zip`` in ``folder``, newest first."""
    found = [
        (int(p.stem.split("_")[-2]), p)
        for p in folder.glob(f"{algo}_*_steps.zip")
        if p.stem.split("_")[-2].isdigit()
    ]
    return [p for _, p in sorted(found, reverse=True)]


def latest_sb3_checkpoint(folder: Path, algo: str) -> Path | None:
    """The newest checkpoint ``{algo}_{steps}_steps.zip`` in ``folder`` (or None)."""
    return next(iter(sb3_checkpoints(folder, algo)), None)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """Arguments of ``splitcbf train``."""
    p = parser or argparse.ArgumentParser(prog="splitcbf train", description=__doc__)
    p.add_argument(
        "--scenario",
        type=scenario_name,
        default="search",
        help="built-in name or TOML file (default search)",
    )
    p.add_argument(
        "--algo",
        choices=sorted({*ALGOS, "mappo"}),
        default="ppo",
        help="sb3: ppo (default) or sac; rllib: ppo (independent, default) or mappo (a critic on "
        "the global state)",
    )
    p.add_argument(
        "--timesteps",
        type=positive_int,
        default=1_000_000,
        help="robot-steps (SB3's count: every robot of every copy is a sub-env), rounded up to "
        "whole rollouts (default 1000000)",
    )
    p.add_argument(
        "--num-envs",
        type=positive_int,
        default=32,
        help="scenario copies; the policy sees copies x robots sub-envs (default 32)",
    )
    p.add_argument(
        "--seed",
        type=seed_below(2**32),
        default=0,
        help="seed of SB3, torch and the env starts (default 0)",
    )
    add_out_args(p, "runs/train/<scenario>")
    p.add_argument(
        "--action-mode",
        choices=("coverage", "velocity"),
        default="coverage",
        help="coverage: the policy proposes eq. 13's coverage term and the env adds the deadline "
        "term (default); velocity: the policy proposes a nominal velocity",
    )
    p.add_argument(
        "--randomize",
        type=checked_float(check_randomize),
        default=30.0,
        help="radius of the seeded start perturbation at every reset (default 30)",
    )
    add_search_args(p, reward=True)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override a constructor argument of the algorithm, e.g. --set n_epochs=10 "
        "--set 'policy_kwargs={\"net_arch\": [128, 128]}'",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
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
        type=non_negative_int,
        default=0,
        metavar="K",
        help="rllib: Ray actors that sample (0: sample in this process)",
    )
    p.add_argument(
        "--envs-per-runner",
        type=positive_int,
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
        type=positive_int,
        default=1,
        metavar="T",
        help="rllib: torch threads of this process (learner; sampling with 0 runners)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=non_negative_int,
        default=1_000_000,
        metavar="STEPS",
        help="save a checkpoint every STEPS robot-steps into OUT/checkpoints (default 1000000; "
        "0: none for sb3, five per run for rllib)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue OUT's run (its config.json settings) from its latest readable checkpoint",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        default=None,
        metavar="RUN",
        help="sb3: start the policy from the weights of an earlier run (its folder or model "
        "file; the same scenario, observation options and network), e.g. random layouts first, "
        "then the fixed one; its optimizer and step count start afresh",
    )


def resume_settings(args: argparse.Namespace, out: Path) -> None:
    """Take a resumed run's settings from ``out/config.json`` (only ``--timesteps`` is new)."""
    config_file = out / "config.json"
    if not config_file.is_file():
        print(f"--resume: {config_file} does not exist; starting a new run")
        return
    config = read_json(config_file)
    args.engine = config.get("engine", "sb3")
    args.scenario = str(out / "scenario.toml")
    for key in ("algo", "seed", "action_mode", "randomize"):
        setattr(args, key, config[key])
    for key, value in Search.of(config).config().items():
        setattr(args, key, value)
    args.checkpoint_every = config.get("checkpoint_every", args.checkpoint_every)
    init_from = config.get("init_from")
    args.init_from = None if init_from is None else Path(init_from)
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
            raise UsageError(f"argument --set: expected KEY=JSON, got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            raise UsageError(f"argument --set {key}: value is not JSON: {value!r}") from None
    check_values(out)  # both engines
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m training.train``: ``splitcbf train`` (same errors and exit status)."""
    from splitcbf_env.cli import main as cli

    return cli(["train", *(sys.argv[1:] if argv is None else argv)])


def run(args: argparse.Namespace) -> int:
    """Run a parsed ``train`` command (in a :class:`~splitcbf_env.outputs.RunFolder`)."""
    if args.resume and args.out is not None:
        resume_settings(args, args.out)
    sc = load_scenario(args.scenario)
    hyper = _overrides(args.set)
    if args.engine != "rllib":
        check_hyperparameters(args.algo, hyper)  # before they can collide with train()'s
    elif args.init_from is not None:
        raise UsageError("--init-from: SB3 runs only (--engine sb3)")
    folder = RunFolder.of_command(args, "train", sc)
    with folder as run:
        if args.engine == "rllib":
            from .rllib_train import run_rllib

            return run_rllib(args, run.path, hyper)
        path = train(
            args.scenario,
            args.algo,
            args.timesteps,
            args.num_envs,
            args.seed,
            run.path,
            args.action_mode,
            args.randomize,
            args.quiet,
            resume=args.resume,
            checkpoint_every=args.checkpoint_every,
            search=Search.of(args),
            init_from=args.init_from,
            **hyper,
        )
    written = [name for name in OUTPUTS if (path.parent / name).exists()]
    print(f"wrote {', '.join(written)} in {path.parent}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
