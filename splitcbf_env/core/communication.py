"""The constants of the communication graph's link draws (docs/model.md §9.2).

Robots i and j hear each other at step k when their centres are within ``range`` and the link is
not dropped. Each unordered pair draws one uniform number per step, so links are symmetric: i
hears j exactly when j hears i. The draws are counter-based (splitmix64 of seed, step and pair),
so they need no generator in the state: the same seed gives the same links, a pickled or copied
state continues identically, and batched environments draw independently of each other.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GOLDEN", "MUL1", "MUL2"]

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
MUL1 = np.uint64(0xBF58476D1CE4E5B9)
MUL2 = np.uint64(0x94D049BB133111EB)
"""splitmix64's constants: the compiled links (``fused/advance.py: _links``) draw with them."""
