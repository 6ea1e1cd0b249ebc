"""RLlib PPO through the filter on a local Ray, then the shared evaluation.

Run: ``python examples/rllib_train.py`` (needs the ``rllib`` and ``train`` extras; about a
minute on 2 cores). It trains one shared policy for a few iterations with the batched RLlib
adapter (16 copies of ``search`` stepped as one batch), writes the same outputs as ``splitcbf
train --engine rllib`` into ``runs/rllib_quick``, and evaluates the result with the harness that
``splitcbf evaluate --policy runs/rllib_quick --trust-model`` uses (an RLlib checkpoint is a pickle:
loading it runs code, so it loads only from a file you trust).
"""

from pathlib import Path

from splitcbf_env.training.evaluate import evaluate, format_table
from splitcbf_env.training.rllib_train import train_rllib

out = Path("runs/rllib_quick")
train_rllib("search", timesteps=32_768, seed=0, out=out, envs_per_runner=16)  # 2 batches
result = evaluate(None, str(out), episodes=3, seed=1000, trust_model=True)  # our own checkpoint
print(format_table([result], ["RLlib PPO, 33k steps"]))
print(f"next: splitcbf evaluate --policy {out} --episodes 50 --trust-model")
