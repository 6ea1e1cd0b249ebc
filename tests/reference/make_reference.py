"""Regenerate the pinned trajectories: `python tests/reference/make_reference.py` from the root.

Recorded at commit 20020ba, before the batched-environment refactor. Regenerate only for a
deliberate change of results, and state it with before/after numbers.
"""

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_pinned import CASES, REF

from splitcbf_env.simulate import simulate

summaries = {}
for name, make in CASES.items():
    traj, summaries[name] = simulate(make())
    np.savez_compressed(REF / f"{name}.npz", **traj.arrays())
(REF / "summaries.json").write_text(json.dumps(summaries, indent=1) + "\n")
