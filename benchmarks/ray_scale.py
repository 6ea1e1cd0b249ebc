"""Throughput on Ray: RLlib training with 0, 1 and 2 env runners, evaluation with 1 and 2 workers.

``python -m benchmarks.ray_scale [--iterations I] [--copies E] [--episodes K] [--out PATH]``
(needs the ``rllib`` extra). One local Ray with the machine's cores serves every measurement.

- training: ``splitcbf train --engine rllib`` on ``search`` for ``I`` PPO iterations of 256 steps
  of every copy (E copies per runner); robot-steps per second of the whole run (sampling and
  learning, Ray start excluded), env steps per second (one env step advances one copy) and the
  share of each runner's time spent inside the env;
- evaluation: ``splitcbf evaluate`` of the CBF baseline on ``search``, K episodes, in this
  process and as Ray tasks on 2 workers (the workers are started once before timing).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from splitcbf_env.training.distributed import ray_session
from splitcbf_env.training.evaluate import evaluate
from splitcbf_env.training.rllib_train import train_rllib

from .common import machine

__all__ = ["main", "measure"]


def _training(runners: int, copies: int, iterations: int, folder: Path) -> dict[str, Any]:
    robots = 4  # search
    batch = 256 * copies * robots * max(runners, 1)
    out = folder / f"train_{runners}"
    train_rllib(
        "search",
        iterations * batch,
        0,
        out,
        quiet=True,
        num_env_runners=runners,
        envs_per_runner=copies,
    )
    config = json.loads((out / "config.json").read_text())
    rate = config["timesteps_done"] / config["wall_s"]
    return {
        "env_runners": runners,
        "copies_per_runner": copies,
        "robot_steps": config["timesteps_done"],
        "wall_s": config["wall_s"],
        "robot_steps_per_s": rate,
        "env_steps_per_s": rate / robots,
        "env_share": config["env_share"],
    }


def _evaluation(workers: int, episodes: int) -> dict[str, Any]:
    # the scenario's own starts (randomize 0), as the recorded numbers; no progress bar
    settings: dict[str, Any] = {"randomize": 0.0, "workers": workers, "quiet": True}
    evaluate("search", "cbf", workers, 0, **settings)  # start (and warm) the workers
    start = time.perf_counter()
    evaluate("search", "cbf", episodes, 1000, **settings)
    wall = time.perf_counter() - start
    return {
        "workers": workers,
        "episodes": episodes,
        "wall_s": wall,
        "episodes_per_s": episodes / wall,
    }


def measure(iterations: int, copies: int, episodes: int) -> dict[str, Any]:
    """Every measurement of the module docstring, on one local Ray."""
    with ray_session(), tempfile.TemporaryDirectory() as tmp:
        training = [_training(k, copies, iterations, Path(tmp)) for k in (0, 1, 2)]
        evaluation = [_evaluation(w, episodes) for w in (1, 2)]
    return {"machine": machine(), "training": training, "evaluation": evaluation}


def main() -> int:
    """Measure, print the tables and write JSON."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.ray_scale", description=__doc__)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--copies", type=int, default=16)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--out", type=Path, default=Path(__file__).with_name("ray_results.json"))
    args = p.parse_args()
    res = measure(args.iterations, args.copies, args.episodes)
    args.out.write_text(json.dumps(res, indent=2) + "\n")
    print("env runners  robot-steps/s  env steps/s  env share")
    for row in res["training"]:
        print(
            f"{row['env_runners']:>10d}  {row['robot_steps_per_s']:>13.0f}  "
            f"{row['env_steps_per_s']:>11.0f}  {row['env_share']:>9.2f}"
        )
    print("workers  episodes/s")
    for row in res["evaluation"]:
        print(f"{row['workers']:>7d}  {row['episodes_per_s']:>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
