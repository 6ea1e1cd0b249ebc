"""The kernels' decorator: a disk cache where one is writable, memory otherwise; the cold notice.

Tests run as root, which ignores permission bits, so unwritable locations are made by putting a
regular file where numba needs a folder (a folder cannot be made under a file, not even by root).
The fused step's own cold notice is checked by the benchmark smoke test (tests/test_benchmarks.py),
whose start-up measurement already compiles it from an empty cache.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

from splitcbf_env.core import compiled

ROOT = Path(__file__).resolve().parents[1]
NO_CACHE = "no writable numba cache"


def _run(code: str, cwd: Path, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1", **env},
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def _cold_then_warm(code: str, tmp_path: Path) -> tuple[str, str]:
    """stderr of ``code`` run twice with one fresh numba cache folder."""
    cache = str(tmp_path / "cache")
    cold, warm = (_run(code, tmp_path, NUMBA_CACHE_DIR=cache) for _ in range(2))
    assert cold.returncode == 0 and warm.returncode == 0, cold.stderr + warm.stderr
    return cold.stderr, warm.stderr


def test_no_writable_cache_compiles_in_memory_with_a_notice(tmp_path):
    """A copy of the package with no writable __pycache__, NUMBA_CACHE_DIR, HOME or XDG cache
    imports and builds an env, decorating every kernel (numba alone fails: "cannot cache function
    ...: no locator"); the env is not stepped, which would compile the whole step in memory."""
    site = tmp_path / "site"
    shutil.copytree(
        ROOT / "splitcbf_env", site / "splitcbf_env", ignore=shutil.ignore_patterns("__pycache__")
    )
    for folder in [site / "splitcbf_env", *(site / "splitcbf_env").rglob("*")]:
        if folder.is_dir():
            (folder / "__pycache__").write_text("")
    blocked = tmp_path / "blocked"
    blocked.write_text("")
    code = (
        "import numpy as np, splitcbf_env\n"
        "from splitcbf_env.core import compiled\n"
        "env = splitcbf_env.BatchedEnv('paper_s1', 1); env.reset(seed=0)\n"
        "print(splitcbf_env.__file__, compiled.CACHE)\n"
    )
    proc = _run(
        code,
        tmp_path,
        PYTHONPATH=str(site),
        NUMBA_CACHE_DIR=str(blocked / "numba"),
        HOME=str(blocked / "home"),
        XDG_CACHE_HOME=str(blocked / "cache"),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == [str(site / "splitcbf_env" / "__init__.py"), "False"]
    lines = proc.stderr.strip().splitlines()  # the notice, then the reset's compile notice
    assert [line for line in lines if NO_CACHE in line] == lines[:1]
    assert all("splitcbf-env: compiling" in line for line in lines[1:])


def test_a_writable_cache_is_used():
    assert compiled.CACHE
    assert compiled.cache_writable()


_TINY = """
from splitcbf_env.core.compiled import kernel, notify_first_compile

@kernel(error_model="numpy")
def twice(x: float) -> float:
    return 2.0 * x

@kernel(error_model="numpy")
def thrice(x: float) -> float:
    return 3.0 * x
"""


def test_the_first_compile_is_announced_once_per_cache(tmp_path):
    """A fresh cache: one line before the compile, said once for two kernels of one notice (a
    reset's and a step's entries); the next process (cache warm) is silent."""
    (tmp_path / "tiny.py").write_text(_TINY)
    code = (
        "from tiny import notify_first_compile, thrice, twice\n"
        "for _ in range(2):\n"
        "    notify_first_compile(twice, 'the tiny kernel')\n"
        "    assert twice(1.5) == 3.0\n"
        "    notify_first_compile(thrice, 'the tiny kernel')\n"
        "    assert thrice(1.5) == 4.5\n"
    )
    assert _cold_then_warm(code, tmp_path) == (
        "splitcbf-env: compiling the tiny kernel (once per install)\n",
        "",
    )
    (tmp_path / "tiny.py").write_text(_TINY + "\n# edited: the cached code is stale\n")
    stale = _run(code, tmp_path, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    assert "compiling the tiny kernel" in stale.stderr
