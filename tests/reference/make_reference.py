"""Regenerate the pinned trajectories: `python tests/reference/make_reference.py [NAME ...]`.

Run from the root; with names, only those cases are rewritten (``env_NAME`` for an env episode
of ``test_pinned.ENV_CASES``). Recorded at commit 20020ba, before
the batched-environment refactor; multi_task re-recorded when its p3 became 1000, all of them
when shares at or below 1e-12 came to count as 0 (docs/model.md §3). Regenerate only
for a deliberate change of results, and state it with before/after numbers.
"""

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT)]  # this checkout's package, whatever is installed
from test_pinned import CASES, ENV_CASES, REF, env_episode

from splitcbf_env.simulate import simulate

PINNED = ("t", "x", "u", "alpha", "h", "v", "a")  # v and a: double integrators only
names = [n for n in sys.argv[1:] if n in CASES] if sys.argv[1:] else list(CASES)
env_names = (
    [n[4:] for n in sys.argv[1:] if n.startswith("env_")] if sys.argv[1:] else list(ENV_CASES)
)
path = REF / "summaries.json"
summaries = json.loads(path.read_text()) if sys.argv[1:] else {}
for name in names:
    traj, summaries[name] = simulate(CASES[name]())
    arrays = traj.arrays()
    np.savez_compressed(
        REF / f"{name}.npz", **{key: arrays[key] for key in PINNED if key in arrays}
    )
path.write_text(json.dumps(summaries, indent=1) + "\n")
for name in env_names:
    np.savez_compressed(REF / f"env_{name}.npz", **env_episode(name))
