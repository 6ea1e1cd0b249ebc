"""Train PPO through the safety filter on a tiny budget, then print how to evaluate the model.

This calls ``splitcbf_env.training.train.train``, the function behind ``splitcbf train``, with the
same defaults (PPO hyperparameters, ``coverage`` action mode, starts randomized within 30) but a
tiny budget: 4 copies of ``search`` x 4 robots = 16 sub-environments (parameter sharing), and
16,384 robot-steps = 4 PPO rollouts of 256 steps x 16 sub-envs, so 1024 steps per copy and three
finished 300-step episodes per copy for the learning curve. Nothing this short learns much; it
shows the pipeline. The output folder holds ``model.zip`` with its ``config.json`` (what
``splitcbf evaluate --policy`` and ``splitcbf compare --model`` load), ``progress.csv`` and the
TensorBoard logs in ``tb/``. ``--tiny`` trains one rollout (4,096 robot-steps; what the tests
run). Run times, each measured once under load from other jobs (load average 11-14) on the
2-core project machine: 174 s for the default budget, 171 s for ``--tiny``::

    python examples/train_sb3.py --out runs/examples/train_sb3

For a real run use the command line, e.g. ``splitcbf train --timesteps 4000000`` (README).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from splitcbf_env.training.train import train


def main(argv: list[str] | None = None) -> None:
    """Train, then print the command that evaluates the model."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/examples/train_sb3"))
    parser.add_argument("--timesteps", type=int, default=16_384, help="robot-steps")
    parser.add_argument("--tiny", action="store_true", help="one rollout: 4,096 robot-steps")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    model = train(
        "search",
        "ppo",
        timesteps=4096 if args.tiny else args.timesteps,
        num_envs=4,
        seed=args.seed,
        out=args.out,
        checkpoint_every=0,  # no checkpoints of a run this short
    )
    print(f"saved {model} (and config.json, progress.csv, tb/ beside it); evaluate it with")
    print(f"  splitcbf evaluate --scenario search --policy {model} --episodes 10 --seed 1000")


if __name__ == "__main__":
    main()
