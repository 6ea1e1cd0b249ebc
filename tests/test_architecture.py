"""Dependency rules: the math imports no RL stack; the main job and the env load no torch or Ray."""

import ast
import fnmatch
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "splitcbf_env"
FORBIDDEN = {"gymnasium", "pettingzoo", "supersuit", "stable_baselines3", "torch", "ray"}


@pytest.mark.parametrize("sub", ["core", "safety", "fused"])
def test_math_modules_import_no_rl_stack(sub):
    for path in (PACKAGE / sub).glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN, f"{path.name} imports {name}"


def test_main_job_does_not_import_torch(tmp_path):
    code = (
        "import sys; from splitcbf_env.cli import main; "
        f"main(['simulate', '--out', {str(tmp_path)!r}, '--quiet']); "
        "assert not {'torch', 'stable_baselines3', 'ray'} & set(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_pettingzoo_env_does_not_import_torch():
    code = (
        "import sys, numpy as np, splitcbf_env; e = splitcbf_env.parallel_env('paper_s2'); "
        "e.reset(seed=0); e.step({a: np.zeros(2) for a in e.agents}); "
        "assert not {'torch', 'stable_baselines3', 'ray'} & set(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_sweep_of_a_builtin_policy_does_not_import_torch_or_ray(tmp_path):
    code = (
        "import sys; from splitcbf_env.cli import main; "
        f"main(['sweep', '--family', 'blocked', '--episodes', '1', '--out', {str(tmp_path)!r}, "
        "'--quiet']); assert not {'torch', 'stable_baselines3', 'ray'} & set(sys.modules)"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_installed_layout_exposes_only_the_package(tmp_path):
    """agents/ and training/ are splitcbf_env.agents/.training; nothing else leaks in."""
    code = (
        "import importlib, importlib.util as u, splitcbf_env.agents, splitcbf_env.training\n"
        "assert u.find_spec('agents') is None and u.find_spec('training') is None\n"
        "for name in ('benchmarks', 'tests', 'examples'):\n"
        "    try:\n"
        "        importlib.import_module('splitcbf_env.' + name)\n"
        "    except ModuleNotFoundError:\n"
        "        continue\n"
        "    raise AssertionError('splitcbf_env.' + name + ' is importable')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, cwd=tmp_path)


def test_the_wheel_lists_every_package_and_its_data():
    """pyproject's hand-kept package list is every folder with an __init__.py, as installed."""
    tools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {"splitcbf_env": "splitcbf_env", **tools["package-dir"]}
    found = {
        ".".join((top, *init.parent.relative_to(ROOT / folder).parts)): init.parent
        for top, folder in folders.items()
        for init in (ROOT / folder).rglob("__init__.py")
    }
    assert sorted(tools["packages"]) == sorted(found)
    for name, folder in found.items():
        data = [f.name for f in folder.iterdir() if f.is_file() and f.suffix not in {".py", ".pyc"}]
        globs = tools["package-data"].get(name, [])
        missing = [f for f in data if not any(fnmatch.fnmatch(f, g) for g in globs)]
        assert not missing, f"{name}: {missing} not in package-data"


def test_envs_and_filter_need_no_torch_or_sb3():
    code = (
        "import sys, numpy as np, splitcbf_env\n"
        "f = splitcbf_env.SafetyFilter('paper_s1'); f.reset(); f(f.world.x0, np.zeros((5, 2)), 0.0)\n"
        "e = splitcbf_env.BatchedEnv('paper_s1', 2); e.reset(seed=0)\n"
        "e.step(np.zeros((2, 5, 2)))\n"
        "bad = {'torch', 'stable_baselines3', 'ray', 'torchrl'} & set(sys.modules)\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
