"""Output folders and files: atomic writes, the lock, the earlier-run policy, run.json, names."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_cli import fails_cleanly

from splitcbf_env import outputs
from splitcbf_env.cli import main
from splitcbf_env.config import builtin_toml, load_scenario, scenario_to_toml
from splitcbf_env.errors import UsageError
from splitcbf_env.outputs import (
    LOCK_FILE,
    RunFolder,
    atomic_path,
    atomic_write_text,
    default_folder,
    read_json,
    safe_name,
)


def test_atomic_write_replaces_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.json"
    atomic_write_text(path, "old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".json" and tmp.name.startswith(".")
        tmp.write_text("half of the ne")
        raise RuntimeError("killed")
    assert path.read_text() == "old"  # an interrupted write leaves the previous version
    atomic_write_text(path, "new")
    assert path.read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_read_json_names_a_cut_file(tmp_path):
    path = tmp_path / "config.json"
    path.write_text('{"engine": "sb')
    with pytest.raises(UsageError, match=r"config\.json is not valid JSON"):
        read_json(path)


def test_run_json_records_the_run_and_its_completion(tmp_path):
    sc = load_scenario("paper_s1")
    with RunFolder(tmp_path / "run", scenario=sc) as run:
        record = json.loads((run.path / "run.json").read_text())
        assert record["complete"] is False and record["finished"] is None
        run.write_json("summary.json", {"x": 1})
    record = json.loads((tmp_path / "run" / "run.json").read_text())
    toml = scenario_to_toml(sc).encode()
    assert record["complete"] is True and record["version"]
    assert record["scenario"] == "paper_s1"
    assert record["scenario_sha256"] == hashlib.sha256(toml).hexdigest()
    assert record["files"] == ["run.json", "summary.json"]
    assert not (tmp_path / "run" / LOCK_FILE).exists()


def test_a_failed_run_stays_incomplete_or_leaves_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt), RunFolder(tmp_path / "a") as run:
        atomic_write_text(run.path / "config.json", "{}")  # as train() writes it
        raise KeyboardInterrupt
    record = json.loads((tmp_path / "a" / "run.json").read_text())
    assert record["complete"] is False and "config.json" in record["files"]
    with pytest.raises(UsageError), RunFolder(tmp_path / "b"):
        raise UsageError("bad policy")
    assert not (tmp_path / "b").exists()  # nothing written: no trace


def test_a_second_writer_is_refused_and_a_dead_ones_lock_taken_over(tmp_path):
    with RunFolder(tmp_path):
        with pytest.raises(UsageError, match=f"pid {os.getpid()}") as info:
            RunFolder(tmp_path).__enter__()
        assert str(tmp_path) in str(info.value) and "another run" in str(info.value)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    ).stdout.strip()
    (tmp_path / LOCK_FILE).write_text(f"{dead}\n")  # left by a killed run
    with RunFolder(tmp_path, force=True) as run:
        assert (run.path / LOCK_FILE).read_text().strip() == str(os.getpid())


def test_an_earlier_run_is_refused_and_force_removes_only_its_files(tmp_path):
    with RunFolder(tmp_path) as run:
        run.write_json("summary.json", {})
        run.write_json("custom.json", {})  # listed in run.json: removed with the run
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / ".trajectory.tmp-99.npz").write_text("left by a kill")
    with pytest.raises(UsageError, match=r"holds an earlier run .*--force"):
        RunFolder(tmp_path).__enter__()
    with RunFolder(tmp_path, force=True):
        assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE, "notes.txt", "run.json"]
    with RunFolder(tmp_path, resume=True) as run:  # a resume keeps the earlier run
        assert "run.json" in run.files


def test_default_folders_are_fresh_and_named_safely(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for hostile in ("/etc/passwd", "../../..", "a/../../b", "..", ""):
        path = default_folder("evaluate", hostile)
        assert path.parent == Path("runs/evaluate") and ".." not in path.parts
        assert safe_name(hostile) not in ("", ".", "..")
    folders = []
    for _ in range(3):
        with RunFolder(None, default=default_folder("simulate", "../x")) as run:
            folders.append(run.path)
            run.write_json("summary.json", {})
    assert folders == [Path("runs/x"), Path("runs/x-2"), Path("runs/x-3")]
    with pytest.raises(UsageError, match="--out is required with --resume"):
        RunFolder(None, default=Path("runs/x"), resume=True)


@pytest.fixture
def no_simulation(monkeypatch):
    """The simulation must not start: the folder is checked first."""

    def refuse(*args, **kwargs):
        raise AssertionError("simulated before checking the output folder")

    monkeypatch.setattr("splitcbf_env.simulate.simulate", refuse)


def test_unwritable_out_fails_before_the_simulation(capsys, tmp_path, monkeypatch, no_simulation):
    file = tmp_path / "file"
    file.write_text("x")
    fails_cleanly(capsys, ["simulate", "--out", str(file)], str(file), "not a folder")
    fails_cleanly(capsys, ["simulate", "--out", str(file / "sub")], "cannot write there")
    fails_cleanly(capsys, ["simulate", "--out", "/proc/splitcbf"], "cannot write there")
    real_open = os.open

    def read_only(path, *args, **kwargs):  # root ignores permission bits: simulate EROFS
        if str(path).endswith(LOCK_FILE):
            raise OSError(30, "Read-only file system")
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(outputs.os, "open", read_only)
    fails_cleanly(capsys, ["simulate", "--out", str(tmp_path)], "Read-only file system")


def test_simulate_refuses_an_earlier_run_unless_forced(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    toml = builtin_toml("paper_s2").replace('name = "paper_s2"', 'name = "../../escape"')
    (tmp_path / "s.toml").write_text(toml.replace("horizon = 20.0", "horizon = 1.0"))
    argv = ["simulate", "--scenario", "s.toml", "--quiet"]
    assert main(argv) == 0 and main(argv) == 0  # a fresh default folder each
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["escape", "escape-2"]
    record = json.loads((tmp_path / "runs" / "escape" / "run.json").read_text())
    assert record["complete"] and record["command"] == ["splitcbf", *argv]
    assert {"summary.json", "trajectory.npz", "trajectories.png"} <= set(record["files"])
    capsys.readouterr()
    fails_cleanly(capsys, [*argv, "--out", "runs/escape"], "earlier run", "--force")
    assert main([*argv, "--out", "runs/escape", "--force"]) == 0


def test_scenario_warnings_are_one_clean_line(capsys, tmp_path):
    path = tmp_path / "late.toml"
    path.write_text(builtin_toml("paper_s1").replace("deadline = 15.0", "deadline = 0.5"))
    assert main(["scenario", "show", str(path)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [err[0]] and err[0].startswith("warning: tasks[0] cannot be reached"), err


def test_version_and_help_import_no_numba_matplotlib_or_torch():
    code = (
        "import sys\nfrom splitcbf_env.cli import main\n"
        "for flag in ('--version', '--help'):\n"
        "    try:\n        main([flag])\n    except SystemExit:\n        pass\n"
        "    heavy = sorted(m for m in ('numba', 'matplotlib', 'torch') if m in sys.modules)\n"
        "    print(flag, heavy, file=sys.stderr)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stderr.splitlines()[-2:] == ["--version []", "--help []"]
