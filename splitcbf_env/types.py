"""Array aliases and shape conventions.

B = batch (environments), N = robots, M = tasks, K = obstacles, T = targets, R = QP rows.
Positions are ``(B, N, 2)``, splitting coefficients ``(B, M, N)``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]
