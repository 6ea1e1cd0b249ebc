"""RLlib PPO through the filter on a local Ray, then the shared evaluation.

Run: ``python examples/rllib_train.py`` (needs the ``rllib`` and ``train`` extras). It starts a
local Ray with 2 CPUs (never a cluster), trains one shared policy for two iterations with the
batched RLlib adapter (16 copies of ``search`` stepped as one batch), writes the same outputs as
``splitcbf train --engine rllib`` into ``runs/rllib_quick``, and evaluates the result with the
harness that ``splitcbf evaluate --policy runs/rllib_quick --trust-model`` uses (an RLlib
checkpoint is a pickle: loading it runs code, so it loads only from a file you trust). ``--tiny``
trains one iteration of one copy (1,024 robot-steps) and evaluates one episode (what the tests
run).
Run times, each measured once under load from other jobs on the 2-core project machine: 59 s
for the default budget (load average near 3), 205 s for ``--tiny`` (load average near 14).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import ray

from splitcbf_env.training.evaluate import evaluate, format_table
from splitcbf_env.training.rllib_train import train_rllib


def main(argv: list[str] | None = None) -> None:
    """Train, evaluate and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/rllib_quick"))
    parser.add_argument("--tiny", action="store_true", help="one iteration of one copy")
    args = parser.parse_args(argv)
    copies, timesteps, episodes = (1, 1024, 1) if args.tiny else (16, 32_768, 3)  # 2 batches
    hyper = {"minibatch_size": 256, "num_epochs": 1} if args.tiny else None
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    try:
        train_rllib("search", timesteps, seed=0, out=args.out, envs_per_runner=copies, hyper=hyper)
        # our own checkpoint, so trusted
        result = evaluate(None, str(args.out), episodes=episodes, seed=1000, trust_model=True)
    finally:
        ray.shutdown()
    print(format_table([result], [f"RLlib PPO, {timesteps} robot-steps"]))
    print(f"next: splitcbf evaluate --policy {args.out} --episodes 50 --trust-model")


if __name__ == "__main__":
    main()
