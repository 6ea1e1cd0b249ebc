"""``python -m benchmarks.run --quick`` runs end to end and writes the expected JSON.

Speed is measured by the benchmark, never asserted here. Parts that need an optional package
(mpe2, vmas) are checked when it is installed and must say ``unavailable`` otherwise.
"""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _check(section: dict, key: str, installed: bool) -> None:
    if installed:
        assert isinstance(section[key], float), section
    else:
        assert "unavailable" in section, section


def test_quick_benchmark_writes_expected_json(tmp_path):
    out = tmp_path / "results.json"
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.run", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "measurement" in proc.stdout
    data = json.loads(out.read_text())

    assert {"command", "machine", "threads", "sizes", "table", "wall_seconds"} <= set(data)
    assert {"processor", "cpu_count", "python", "versions"} <= set(data["machine"])
    assert "--quick" in data["command"]
    assert "torch_num_threads" in data["threads"]

    qp = data["qp"]
    assert isinstance(qp["exact"]["us_per_qp"], float)
    assert isinstance(qp["kernel"]["us_per_qp"], float)
    osqp = qp["qpsolvers"]["osqp"]
    assert {"us_per_qp", "exact_speedup", "max_diff_ok", "max_diff_interior"} <= set(osqp)
    assert "max_diff" in qp["reference"] or "unavailable" in qp["reference"]

    assert isinstance(data["single_env"]["ours"]["per_second"], float)
    _check(data["single_env"]["mpe2"], "per_second", _has("mpe2"))
    assert set(data["vec_env"]) == {"1", "8"}
    for pair in data["vec_env"].values():
        _check(pair["ours"], "env_steps_per_second", _has("stable_baselines3"))
        _check(pair["vmas"], "env_steps_per_second", _has("vmas"))

    scaling = data["scaling"]["10"]
    assert isinstance(scaling["ours_ms"], float)
    assert isinstance(scaling["baseline_ms"]["osqp"], float)
    _check(data["memory"]["ours"], "max_rss_mb", _has("stable_baselines3"))
    _check(data["memory"]["vmas"], "max_rss_mb", _has("vmas"))
    if _has("stable_baselines3"):
        assert isinstance(data["memory"]["ours"]["tracemalloc_peak_mb"], float)

    targets = data["targets"]
    assert isinstance(targets["velocity_single"]["per_second"], float)
    _check(targets["ppo"], "env_share", _has("stable_baselines3"))
    assert set(targets["ring"]) == {"10", "40"}
    assert all(isinstance(r["ms_per_step"], float) for r in targets["ring"].values())
    assert {"cold_seconds", "warm_seconds"} <= set(targets["startup"])

    row_keys = {"measurement", "ours", "baseline", "ratio", "target", "met"}
    assert data["table"] and all(set(row) == row_keys for row in data["table"])
