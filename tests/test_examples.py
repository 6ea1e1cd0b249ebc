"""Every client example runs end to end on its tiny budget (``--tiny``).

Each runs its own ``main`` in this process (the heavy imports, torch above all, are shared with the
other tests), except the RLlib example: it starts its own Ray, which cannot share a process with
another (``tests/conftest.py``'s ``local_ray``), so it runs in a fresh one. No timeout: how long a run takes depends on the machine, never on this test. The BenchMARL
example needs its own virtual environment (BenchMARL 1.5 pins an older torchrl), so ``.ci/run``
runs it there; it is skipped here unless BenchMARL is installed.
"""

import importlib.util
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

# example, the modules it needs, the line its output must contain
CASES = [
    ("train_sb3.py", ("stable_baselines3",), "saved "),
    ("supersuit_sb3.py", ("stable_baselines3", "supersuit"), "evaluation return per robot"),
    ("torchrl_mappo.py", ("torchrl",), "iteration 0: mean reward"),
    ("tianshou_ppo.py", ("tianshou",), "evaluation return"),
    ("rllib_train.py", ("ray.rllib",), "next: splitcbf evaluate"),
    ("benchmarl_mappo.py", ("benchmarl",), "mean episode return"),
]


def _installed(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:  # the parent package is missing
        return False


@pytest.fixture
def torch_threads():
    """The examples set torch's intra-op threads to one: the other tests get the setting back."""
    torch = pytest.importorskip("torch")
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


@pytest.mark.parametrize(("example", "needs", "expected"), CASES, ids=[c[0] for c in CASES])
def test_example_runs_on_its_tiny_budget(
    tmp_path, monkeypatch, capsys, torch_threads, example, needs, expected
):
    missing = [m for m in needs if not _installed(m)]
    if missing:
        pytest.skip(f"needs {', '.join(missing)}")
    args = ["--tiny"]
    if example in ("train_sb3.py", "rllib_train.py"):
        args += ["--out", str(tmp_path / "run")]
    if example == "rllib_train.py":
        proc = subprocess.run(
            [sys.executable, str(EXAMPLES / example), *args],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=False,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        out = proc.stdout
    else:
        monkeypatch.chdir(tmp_path)  # whatever an example writes lands here
        runpy.run_path(str(EXAMPLES / example), run_name="example")["main"](args)
        out = capsys.readouterr().out
    assert expected in out, out[-2000:]
