"""Fixtures of the scale-out tests: a local Ray (2 CPUs, never a cluster) and a file poller."""

import os
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="session")
def local_ray(tmp_path_factory):
    """``ray.init(num_cpus=2)``; its workers can import ``tests/dying_policy.py``.

    ``marker`` is the file that arms :class:`dying_policy.DyingCBF`: while it is missing, the
    first worker that builds the policy writes it and exits at once.
    """
    ray = pytest.importorskip("ray")
    marker = tmp_path_factory.mktemp("ray") / "died_once"
    saved = dict(os.environ)
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(TESTS), saved.get("PYTHONPATH")]))
    os.environ["SPLITCBF_DYING_MARKER"] = str(marker)
    try:  # the raylet, and so every worker, inherits the environment of this call
        ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    finally:
        os.environ.clear()
        os.environ.update(saved)
    yield SimpleNamespace(address=ray.get_runtime_context().gcs_address, marker=marker)
    ray.shutdown()


@pytest.fixture
def wait_for():
    """``wait_for(ready, proc, log)``: poll ``ready()`` until it holds while the subprocess
    ``proc`` (writing to the file ``log``) still runs; a guard of 300 s against hangs."""

    def wait(ready, proc, log, limit=300.0):
        deadline = time.monotonic() + limit
        while not ready():
            assert proc.poll() is None, f"the run ended early: {log.read_text()[-2000:]}"
            assert time.monotonic() < deadline, "no checkpoint appeared"
            time.sleep(0.05)

    return wait
