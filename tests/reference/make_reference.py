"""Regenerate the pinned trajectories: `python tests/reference/make_reference.py [NAME ...]`.

Run from the root; with names, only those cases are rewritten. Recorded at commit 20020ba, before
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
from test_pinned import CASES, REF

from splitcbf_env.simulate import simulate

PINNED = ("t", "x", "u", "alpha", "h")
names = sys.argv[1:] or list(CASES)
path = REF / "summaries.json"
summaries = json.loads(path.read_text()) if sys.argv[1:] else {}
for name in names:
    traj, summaries[name] = simulate(CASES[name]())
    arrays = traj.arrays()
    np.savez_compressed(REF / f"{name}.npz", **{key: arrays[key] for key in PINNED})
path.write_text(json.dumps(summaries, indent=1) + "\n")
