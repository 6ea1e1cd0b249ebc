"""The kernels run as plain Python (``NUMBA_DISABLE_JIT=1``, the debugging mode) and give the
pinned results: env episodes (single integrators, unicycles, failures under limited
communication), ``simulate``, and the compiled ``SafetyFilter``'s answer to a call."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent

CODE = """
import json, sys, warnings
import numpy as np
import numba
assert numba.config.DISABLE_JIT
from splitcbf_env.core.compiled import kernel
assert not hasattr(kernel()(lambda v: v), "signatures")  # plain functions, not dispatchers
warnings.simplefilter("ignore", RuntimeWarning)  # splitmix64 wraps on purpose (numpy warns)
sys.path.insert(0, sys.argv[1])
import test_pinned as tp
worst = {}
for name in ("paper_s1", "failure_comm", "paper_s1_unicycle"):
    ref, got = np.load(tp.REF / f"env_{name}.npz"), tp.env_episode(name)
    worst[name] = max(float(np.max(np.abs(1.0 * got[k] - ref[k]))) for k in tp.ENV_KEYS)
traj, _ = tp.simulate(tp.CASES["paper_s1"]())
ref = np.load(tp.REF / "paper_s1.npz")
worst["simulate"] = max(float(np.max(np.abs(traj.arrays()[k] - ref[k]))) for k in ("x", "alpha"))
from test_plain_python import filter_call
out = filter_call()
print(json.dumps({**worst, "filter": [out.u.tolist(), out.alpha.tolist()]}))
"""


def filter_call():
    """A ``SafetyFilter`` call one step after a reset at paper_s1's starts."""
    from splitcbf_env import SafetyFilter

    f = SafetyFilter("paper_s1")
    f.reset(f.world.x0)
    return f(f.world.x0 + 0.5, np.full((5, 2), 10.0), 0.05)


def run_plain(code: str, *args: str, cwd: Path) -> str:
    """Run ``code`` (``sys.argv[1:]`` = ``args``) in a fresh interpreter in plain-Python mode,
    in ``cwd``; assert that it succeeds and return its stdout."""
    done = subprocess.run(
        [sys.executable, "-c", code, *args],
        env={**os.environ, "NUMBA_DISABLE_JIT": "1"},
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_plain_python_mode_reproduces_the_pinned_outputs(tmp_path):
    worst = json.loads(run_plain(CODE, str(TESTS), cwd=tmp_path).strip().splitlines()[-1])
    u, alpha = (np.array(v) for v in worst.pop("filter"))
    assert set(worst) == {"paper_s1", "failure_comm", "paper_s1_unicycle", "simulate"}
    assert all(value <= 1e-6 for value in worst.values()), worst
    compiled = filter_call()
    np.testing.assert_allclose(u, compiled.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(alpha, compiled.alpha, rtol=0, atol=1e-9)
