"""``splitcbf train --engine rllib``: RLlib PPO (new API stack) through the safety filter, on Ray.

One RLModule (``shared``) serves every robot (parameter sharing). ``algo="ppo"`` (independent
PPO): RLlib's default PPO module, actor and critic on each robot's own observation.
``algo="mappo"``: the actor still acts on each robot's observation, the critic reads the global
state (:class:`.mappo_module.MAPPOModule`; the env hands it over with ``global_state=True``).
Each env runner holds one :class:`~splitcbf_env.envs.rllib.SplitCBFMultiAgentEnv` of ``envs_per_runner`` copies stepped as
one batch; ``num_env_runners`` = 0 samples in this process. Timesteps are robot-steps (RLlib's
agent steps), as in the SB3 path; the default batch is 256 steps of every copy of every runner.

Writes into ``out`` what the SB3 path writes: ``config.json`` (``engine`` = ``"rllib"``, the
resolved settings, wall time and the env share), ``scenario.toml``, ``progress.csv`` (the same
columns), TensorBoard logs in ``tb/``, algorithm checkpoints ``checkpoints/step_<robot-steps>``
(complete ones only: each is written under a temporary name and renamed) and the final shared
module in ``model/`` (what ``splitcbf evaluate --policy OUT`` loads). ``resume`` restores the
latest checkpoint (weights, optimizer, connector state) and trains on up to the requested total.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from tqdm import tqdm

from splitcbf_env.config import Scenario, load_scenario, scenario_to_toml
from splitcbf_env.envs.rllib import SplitCBFMultiAgentEnv
from splitcbf_env.errors import UsageError
from splitcbf_env.outputs import atomic_path, atomic_write_json, atomic_write_text

from .curve import WINDOW, EpisodeTally, curve_row, read_curve, write_curve
from .distributed import ray_session
from .mappo_module import MAPPOModule
from .rllib_policy import MODULE_ID
from .search_options import NO_SEARCH, Search

__all__ = [
    "RLLIB_ALGOS",
    "StatsCallback",
    "StatsEnv",
    "latest_rllib_checkpoint",
    "ppo_config",
    "run_rllib",
    "train_rllib",
]

_EPISODES = ("splitcbf", "episodes")  # per-copy episode statistics, as an item series
_ENV_S = ("splitcbf", "env_s")  # seconds spent inside the env per sample() call

MODEL_DEFAULTS: dict[str, Any] = {"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh"}
"""The shared module's network (SB3's MlpPolicy default), overridable with ``model_config``."""

RLLIB_ALGOS = ("ppo", "mappo")
"""What ``--engine rllib`` trains: independent PPO, or MAPPO with a critic on the global state."""


class StatsEnv(SplitCBFMultiAgentEnv):
    """The RLlib env plus per-copy episode statistics and the wall time spent inside it."""

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        """Build the env (see :class:`SplitCBFMultiAgentEnv`) and empty statistics."""
        super().__init__(config)
        self.finished: list[dict[str, float]] = []
        self.env_seconds = 0.0
        self._tally = EpisodeTally(self.copies)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """Reset every copy and its running statistics."""
        start = time.perf_counter()
        self._tally = EpisodeTally(self.copies)
        result = super().reset(seed=seed, options=options)
        self.env_seconds += time.perf_counter() - start
        return result

    def step(self, action_dict: Any) -> Any:
        """Step, then record the statistics of every copy whose episode ended."""
        start = time.perf_counter()
        live = np.any(self._live, axis=1)
        result = super().step(action_dict)
        assert self.last is not None
        self.finished.extend(stats for _, stats in self._tally.add(self.last, live))
        self.env_seconds += time.perf_counter() - start
        return result


class StatsCallback(RLlibCallback):
    """Hands each runner's finished-episode statistics and env time to the driver."""

    def on_sample_end(  # type: ignore[override]  # RLlib passes these by keyword
        self, *, env_runner: Any, metrics_logger: Any, **kwargs: Any
    ) -> None:
        """Log the statistics gathered since the last ``sample()`` call as item series."""
        env = env_runner.env.envs[0].unwrapped
        for stats in env.finished:
            metrics_logger.log_value(_EPISODES, stats, reduce="item_series")
        metrics_logger.log_value(_ENV_S, env.env_seconds, reduce="item_series")
        env.finished.clear()
        env.env_seconds = 0.0


def _shared(agent_id: Any, episode: Any, **kwargs: Any) -> str:
    """Every agent maps to the shared module."""
    return MODULE_ID


def ppo_config(
    scenario: Scenario,
    seed: int,
    action_mode: str,
    randomize: float,
    num_env_runners: int,
    envs_per_runner: int,
    hyper: dict[str, Any],
    algo: str = "ppo",
    search: Search = NO_SEARCH,
) -> tuple[PPOConfig, dict[str, Any]]:
    """The PPO config of ``algo`` and the resolved hyperparameters (PPO's ``training()`` keywords).

    ``hyper`` overrides the defaults; its ``model_config`` entry updates the network (for
    ``mappo`` only ``fcnet_hiddens`` and ``fcnet_activation``, which both nets use).
    """
    if algo not in RLLIB_ALGOS:
        raise UsageError(
            f"argument --algo: --engine rllib trains {' or '.join(RLLIB_ALGOS)}, got {algo}"
        )
    robots = len(scenario.robots)
    params: dict[str, Any] = {
        "train_batch_size_per_learner": 256 * envs_per_runner * robots * max(num_env_runners, 1),
        "minibatch_size": 2048,
        "num_epochs": 5,
        "lr": 3e-4,
        "gamma": 0.995,
        "lambda_": 0.95,
        "clip_param": 0.2,
        "vf_loss_coeff": 0.5,
        "use_kl_loss": False,
        "grad_clip": 0.5,
        "model_config": MODEL_DEFAULTS,
        **hyper,
    }
    params["model_config"] = {**MODEL_DEFAULTS, **params["model_config"]}
    training = {k: v for k, v in params.items() if k != "model_config"}
    env_config = {
        "scenario": scenario,
        "num_envs": envs_per_runner,
        "action_mode": action_mode,
        "randomize": randomize,
        "global_state": algo == "mappo",
        **search.env_options(),
    }
    module = RLModuleSpec(model_config=params["model_config"])
    if algo == "mappo":
        unknown = sorted(set(params["model_config"]) - set(MODEL_DEFAULTS))
        if unknown:
            raise UsageError(
                f"--set model_config: mappo's nets take only {', '.join(MODEL_DEFAULTS)}, "
                f"not {', '.join(unknown)}"
            )
        module = RLModuleSpec(module_class=MAPPOModule, model_config=params["model_config"])
    try:
        config = (
            PPOConfig()
            .environment(StatsEnv, env_config=env_config)
            .env_runners(
                num_env_runners=num_env_runners,
                num_envs_per_env_runner=1,
                num_cpus_per_env_runner=1,
                rollout_fragment_length="auto",
            )
            .multi_agent(
                policies={MODULE_ID}, policy_mapping_fn=_shared, count_steps_by="agent_steps"
            )
            .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={MODULE_ID: module}))
            .training(**training)
            .callbacks(StatsCallback)
            .debugging(seed=seed)
        )
    except TypeError as exc:  # an unknown --set key
        raise UsageError(f"--set: not a PPO training() setting: {exc}") from None
    return config, params


def latest_rllib_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """The newest complete checkpoint ``step_<robot-steps>`` in ``folder`` and its step count."""
    found = [
        (int(p.name.removeprefix("step_")), p)
        for p in folder.glob("step_*")
        if p.name.removeprefix("step_").isdigit() and (p / "rllib_checkpoint.json").is_file()
    ]
    if not found:
        return None
    steps, path = max(found)
    return path, steps


def _save_checkpoint(algo: Any, folder: Path, steps: int) -> Path:
    """Save under a temporary name, then rename: a kill never leaves a partial ``step_*``."""
    final = folder / f"step_{steps:012d}"
    with atomic_path(final) as partial:
        algo.save_to_path(str(partial.resolve()))
    return final


def _items(value: Any) -> list[Any]:
    """An item series from a result: RLlib hands over one item unwrapped, none as absent/NaN."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return []
    return list(value) if isinstance(value, list) else [value]


def _train_metrics(result: dict[str, Any]) -> dict[str, float]:
    """The shared module's learner statistics of one iteration (scalars only)."""
    learner = result.get("learners", {}).get(MODULE_ID, {})
    return {
        k: float(v) for k, v in learner.items() if isinstance(v, int | float) or hasattr(v, "item")
    }


def train_rllib(
    scenario: str | Path | Scenario,
    timesteps: int,
    seed: int,
    out: Path,
    *,
    action_mode: str = "coverage",
    randomize: float = 30.0,
    quiet: bool = False,
    num_env_runners: int = 0,
    envs_per_runner: int = 16,
    address: str | None = None,
    resume: bool = False,
    checkpoint_every: int | None = None,
    hyper: dict[str, Any] | None = None,
    torch_threads: int = 1,
    algo: str = "ppo",
    search: Search = NO_SEARCH,
) -> Path:
    """Train ``algo`` (:data:`RLLIB_ALGOS`); return the folder of the saved shared module (see
    the module docstring).

    ``torch_threads`` is this process's torch thread count (learner, and sampling when
    ``num_env_runners`` = 0); Ray's env runners use one thread each. ``search``: coverage
    memory and random target layouts of the env.
    """
    import torch
    from torch.utils.tensorboard import SummaryWriter

    torch.set_num_threads(torch_threads)

    if num_env_runners < 0 or envs_per_runner < 1:
        raise UsageError("--num-env-runners must be >= 0 and --envs-per-runner >= 1")
    out = Path(out).resolve()  # RLlib's checkpoint paths must be absolute (pyarrow URIs)
    out.mkdir(parents=True, exist_ok=True)
    sc = load_scenario(scenario)
    folder = out / "checkpoints"
    folder.mkdir(exist_ok=True)
    start_from = latest_rllib_checkpoint(folder) if resume else None
    done = 0 if start_from is None else start_from[1]
    every = checkpoint_every or max(timesteps // 5, 1)
    config, params = ppo_config(
        sc,
        seed,
        action_mode,
        randomize,
        num_env_runners,
        envs_per_runner,
        dict(hyper or {}),
        algo,
        search,
    )
    settings: dict[str, Any] = {
        "engine": "rllib",
        "scenario": sc.name,
        "scenario_toml": scenario_to_toml(sc),
        "algo": algo,
        "timesteps": timesteps,
        "num_env_runners": num_env_runners,
        "envs_per_runner": envs_per_runner,
        "address": address,
        "seed": seed,
        "action_mode": action_mode,
        "randomize": randomize,
        **search.config(),
        "hyperparameters": params,
        "robots": len(sc.robots),
        "checkpoint_every": checkpoint_every,
        "torch_threads": torch_threads,
        "resumed_from": done if start_from is not None else None,
        "ray": ray.__version__,
    }
    atomic_write_json(out / "config.json", settings)
    atomic_write_text(out / "scenario.toml", settings["scenario_toml"])
    if resume:
        where = "the beginning (no checkpoint)" if start_from is None else start_from[0]
        print(f"resuming {out} from {where}: {done} robot-steps done, training to {timesteps}")
    rows = read_curve(out / "progress.csv", done)
    episodes = int(rows[-1]["episodes"]) if rows else 0
    window: list[dict[str, float]] = []
    with ray_session(address):
        trainer = config.build_algo()
        if start_from is not None:
            trainer.restore_from_path(str(start_from[0].resolve()))
        writer = SummaryWriter(str(out / "tb" / f"rllib_{algo}"), purge_step=done or None)
        bar = tqdm(total=timesteps, initial=done, unit="step", disable=quiet)
        start = time.perf_counter() - (rows[-1]["wall_s"] if rows else 0.0)
        session_start, env_s = time.perf_counter(), 0.0
        next_checkpoint = done + every
        while done < timesteps:
            result = trainer.train()
            runners = result["env_runners"]
            steps = int(runners["num_module_steps_sampled"][MODULE_ID])
            done += steps
            bar.total = max(bar.total, done)  # RLlib samples whole batches: can overshoot
            bar.update(steps)
            stats = runners.get("splitcbf", {})
            new = _items(stats.get("episodes"))
            window = (window + new)[-WINDOW:]
            episodes += len(new)
            env_s += float(sum(_items(stats.get("env_s"))))
            scalars = _train_metrics(result)
            if window:
                rows.append(curve_row(done, time.perf_counter() - start, episodes, window))
                write_curve(out / "progress.csv", rows)
                scalars.update({f"rollout/{k}": v for k, v in rows[-1].items()})
            for key, value in scalars.items():
                writer.add_scalar(key, value, done)
            if done >= next_checkpoint or done >= timesteps:
                _save_checkpoint(trainer, folder, done)
                next_checkpoint = done + every
        bar.close()
        if done > timesteps:
            print(f"trained {done} robot-steps: RLlib samples whole train batches ({steps} last)")
        writer.close()
        model = out / "model"
        module = trainer.get_module(MODULE_ID)
        assert module is not None
        with atomic_path(model) as partial:
            module.save_to_path(str(partial.resolve()))
        trainer.stop()
    wall = time.perf_counter() - session_start
    runners_n = max(num_env_runners, 1)
    settings.update(
        wall_s=wall,
        timesteps_done=done,
        env_s=env_s,
        env_share=env_s / (wall * runners_n),
    )
    atomic_write_json(out / "config.json", settings)
    return model


def run_rllib(args: argparse.Namespace, out: Path, hyper: dict[str, Any]) -> int:
    """Run a parsed ``splitcbf train --engine rllib`` command."""
    path = train_rllib(
        args.scenario,
        args.timesteps,
        args.seed,
        out,
        action_mode=args.action_mode,
        randomize=args.randomize,
        quiet=args.quiet,
        num_env_runners=args.num_env_runners,
        envs_per_runner=args.envs_per_runner,
        address=args.address,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        hyper=hyper,
        torch_threads=args.torch_threads,
        algo=args.algo,
        search=Search.of(args),
    )
    print(f"saved {path}")
    return 0
