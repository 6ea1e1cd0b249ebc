"""The kernels' disk cache follows their sources: an edit in any kernel module reaches every
kernel that calls it (numba alone checks a kernel against its own file only)."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from splitcbf_env.core import compiled

ROOT = Path(__file__).resolve().parents[1]

CALLEE = "from splitcbf_env.core.compiled import kernel\n\n\n@kernel()\ndef bump(x):\n    return x + {}\n"
CALLER = (
    "from splitcbf_env.core.compiled import kernel\nfrom splitcbf_env.core.toy_callee import bump"
    "\n\n\n@kernel()\ndef twice(x):\n    return 2.0 * bump(x)\n"
)


def _twice(site: Path, cache: Path) -> str:
    code = "from splitcbf_env.fused.toy_caller import twice; print(twice(1.0))"
    env = {**os.environ, "PYTHONPATH": str(site), "NUMBA_CACHE_DIR": str(cache)}
    done = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=site,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_an_edited_callee_in_another_file_is_compiled_again(tmp_path):
    """A caller in fused/ cached with a callee in core/; editing the callee changes the result
    (with numba's own check the second run would print the stale 4.0)."""
    site = tmp_path / "site"
    package = site / "splitcbf_env"
    shutil.copytree(ROOT / "splitcbf_env", package, ignore=shutil.ignore_patterns("__pycache__"))
    (package / "core" / "toy_callee.py").write_text(CALLEE.format("1.0"))
    (package / "fused" / "toy_caller.py").write_text(CALLER)
    cache = tmp_path / "cache"
    assert _twice(site, cache) == "4.0"
    assert _twice(site, cache) == "4.0"  # loaded from the cache
    (package / "core" / "toy_callee.py").write_text(CALLEE.format("100.0"))
    assert _twice(site, cache) == "202.0"


def test_a_stale_folder_loses_its_compiled_files_and_a_current_one_keeps_them(tmp_path):
    for name in ("m.f-1.py311.nbi", "m.f-1.py311.1.nbc"):
        (tmp_path / name).write_text("x")
    (tmp_path / "keep.txt").write_text("x")
    compiled.refresh_cache_folder(tmp_path, "one")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt", compiled.STAMP]
    (tmp_path / "m.f-1.py311.nbi").write_text("x")
    compiled.refresh_cache_folder(tmp_path, "one")
    assert (tmp_path / "m.f-1.py311.nbi").exists()
    compiled.refresh_cache_folder(tmp_path, "two")
    assert not (tmp_path / "m.f-1.py311.nbi").exists()
    assert (tmp_path / compiled.STAMP).read_text() == "two"


def test_every_kernel_module_is_in_the_stamped_folders():
    """A kernel outside KERNEL_FOLDERS would not be part of the digest."""
    users = {
        path.relative_to(ROOT / "splitcbf_env").parts[0]
        for path in (ROOT / "splitcbf_env").rglob("*.py")
        if re.search(r"@kernel\(", path.read_text())
    }
    assert users and users <= set(compiled.KERNEL_FOLDERS)
