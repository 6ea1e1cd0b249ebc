"""``benchmarks.run --smoke`` runs end to end (in this process, on the least work) and writes the
expected JSON; optional baselines that are missing or broken are reported as what they are.

Speed is measured by the benchmark, never asserted here, and nothing here depends on it (no
timeout). Parts that need an optional package (mpe2, vmas) are checked when it is installed and
must say ``unavailable`` otherwise. The start-up measurement's cold and warm processes also check
the compiled step's cold notice (printed once, with an empty numba cache; a warm run is silent),
so the suite compiles the fused step from nothing only once.
"""

import importlib.util
import json
import subprocess
import sys
from dataclasses import asdict
from types import SimpleNamespace

import pytest

from benchmarks import envs, run
from benchmarks import targets as target_runs
from benchmarks.common import SMOKE, Unavailable, optional_import


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _check(section: dict, key: str, installed: bool) -> None:
    if installed:
        assert isinstance(section[key], float), section
    else:
        assert "unavailable" in section, section


def test_smoke_benchmark_writes_expected_json(tmp_path, capsys, monkeypatch):
    started = []  # the start-up measurement's processes: the only ones of benchmarks.targets

    def record(*args, check, **kwargs):
        started.append(subprocess.run(*args, check=check, **kwargs))
        return started[-1]

    monkeypatch.setattr(target_runs, "subprocess", SimpleNamespace(run=record))
    out = tmp_path / "results.json"
    run.main(["--smoke", "--out", str(out)])
    assert "measurement" in capsys.readouterr().out
    data = json.loads(out.read_text())

    assert {"command", "machine", "threads", "sizes", "table", "wall_seconds"} <= set(data)
    assert {"processor", "cpu_count", "python", "versions"} <= set(data["machine"])
    assert data["sizes"] == json.loads(json.dumps(asdict(SMOKE)))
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
    boot = targets["startup"]  # --smoke times no cold start (a whole compile)
    assert boot["cold_seconds"] is None and isinstance(boot["warm_seconds"], float)
    assert all(
        isinstance(targets["filter"][k], float) for k in ("us_per_call", "kernel_us_per_call")
    )
    assert [proc.stderr for proc in started] == [""]  # warm: no compile notice

    row_keys = {"measurement", "ours", "baseline", "ratio", "target", "met"}
    assert data["table"] and all(set(row) == row_keys for row in data["table"])


class _Broken:
    """A meta-path finder under which importing ``module`` (or a submodule) raises ``error``."""

    def __init__(self, module, error):
        self.module, self.error = module, error

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == self.module:
            raise self.error


def _break(monkeypatch, module, error):
    monkeypatch.setattr(sys, "meta_path", [_Broken(module, error), *sys.meta_path])
    for name in [m for m in sys.modules if m.split(".")[0] == module]:
        monkeypatch.delitem(sys.modules, name)


def test_a_broken_baseline_is_reported_as_broken(monkeypatch):
    _break(monkeypatch, "mpe2", AttributeError("module 'numpy' has no attribute 'bool8'"))
    with pytest.raises(Unavailable) as info:
        envs.mpe2_single(0.0, 10)
    assert str(info.value) == (
        "importing mpe2.simple_spread_v4 failed: "
        "AttributeError(\"module 'numpy' has no attribute 'bool8'\")"
    )


def test_a_missing_baseline_is_reported_as_missing(monkeypatch):
    _break(monkeypatch, "vmas", ModuleNotFoundError("No module named 'vmas'", name="vmas"))
    with pytest.raises(Unavailable, match=r"^vmas is not installed$"):
        envs.vmas_batch(1)


def test_a_missing_dependency_of_an_installed_baseline_is_named(monkeypatch):
    _break(monkeypatch, "mpe2", ModuleNotFoundError("No module named 'pygame'", name="pygame"))
    with pytest.raises(Unavailable, match=r"importing mpe2\.simple_spread_v4 failed: .*pygame"):
        optional_import(*envs.MPE2_SPREAD)


def test_an_older_module_name_is_the_fallback():
    assert optional_import("json.no_such_v4", "json.decoder").__name__ == "json.decoder"
    with pytest.raises(Unavailable, match=r"has none of json\.a, json\.b$"):
        optional_import("json.a", "json.b")


def test_ring_rows_compare_each_size_with_the_one_before():
    """Each ring size against the one 10x smaller (<= 12x), the largest at <= 25 ms when 10,000."""
    ring = {
        str(n): {"robots": n, "steps": 1, "ms_per_step": ms}
        for n, ms in ((100, 1.0), (1000, 8.0), (10_000, 130.0))
    }
    targets = {
        "ppo": {"unavailable": "-"},
        "ring": ring,
        "startup": {"cold_seconds": 2.0, "warm_seconds": 1.0},
        "filter": {"calls": 1, "us_per_call": 30.0, "kernel_us_per_call": 12.0},
    }
    rows = {r.measurement.split(" (")[0]: r for r in run._target_rows(targets)}
    call = rows["us per SafetyFilter call, paper_s1, B=1"]
    assert (call.ours, call.baseline, call.ratio, call.met) == (
        "30",
        "12",
        "2.5x the kernel",
        False,
    )
    assert rows["ms/step ring N=1000 vs N=100"].met is True
    assert rows["ms/step ring N=10000 vs N=1000"].met is False  # 16.25x
    large = rows["ms/step ring N=10000"]
    assert (large.target, large.met) == ("<= 25 ms", False)
    ring["10000"] = {"robots": 10_000, "unavailable": "reset: MemoryError: 23.6 GiB"}
    rows = {r.measurement.split(" (")[0]: r for r in run._target_rows(targets)}
    for name in ("ms/step ring N=10000 vs N=1000", "ms/step ring N=10000"):  # not measured
        assert (rows[name].ours, rows[name].met) == ("unavailable", None)
    del ring["10000"]
    rows = {r.measurement.split(" (")[0]: r for r in run._target_rows(targets)}
    assert rows["ms/step ring N=1000"].met is None  # no target below 10,000 robots
