"""The `splitcbf` command's user errors (one line, exit status 2, no traceback), help and version."""

import argparse
import json

import pytest

from splitcbf_env import __version__
from splitcbf_env.cli import build_parser, main
from splitcbf_env.config import BUILTIN_SCENARIOS, builtin_toml


def fails_cleanly(capsys, argv, *needles):
    """Run the command; it must exit with 2 and one error line naming ``needles``."""
    assert main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("splitcbf: error: ") and "Traceback" not in captured.err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def missing_deadline(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(builtin_toml("paper_s1").replace("deadline = 15.0\n", ""))
    return str(path)


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["simulate", "--backend", "qpsolvers", "--solver", "nosuch"], ["--solver", "'nosuch'"]),
        (["simulate", "--solver", "osqp"], ["--solver", "--backend qpsolvers"]),
        (["simulate", "--randomize", "-1"], ["--randomize"]),
        (["simulate", "--randomize", "nan"], ["--randomize"]),
        (["simulate", "--randomize", "1e308"], ["--randomize", "[0, 1e6]"]),
        (["evaluate", "--randomize", "1e308"], ["--randomize", "[0, 1e6]"]),
        (["sweep", "--randomize", "1e308"], ["--randomize", "[0, 1e6]"]),
        (["simulate", "--seed", "x"], ["--seed"]),
        (["simulate", "--seed", "-1"], ["--seed", "'-1'"]),
        (["simulate", "--seed", "1e30"], ["--seed", "'1e30'"]),
        (["simulate", "--seed", str(2**63)], ["--seed", "2**63"]),
        (["simulate", "--scenario", "paper-s1"], ["did you mean 'paper_s1'?"]),
        (["simulate", "--scenario", "nosuch"], ["'nosuch'", "paper_s1"]),
        (["simulate", "--bogus"], ["--bogus"]),
        (["simulat"], ["'simulat'", "simulate"]),
        ([], ["COMMAND"]),
        (["scenario", "show", "nosuch"], ["'nosuch'"]),
    ],
)
def test_user_errors_are_one_line_with_status_2(capsys, tmp_path, argv, needles):
    fails_cleanly(
        capsys, [*argv, "--out", str(tmp_path)] if argv[:1] == ["simulate"] else argv, *needles
    )


def test_missing_field_is_named(capsys, missing_deadline, tmp_path):
    line = fails_cleanly(
        capsys, ["simulate", "--scenario", missing_deadline, "--out", str(tmp_path)]
    )
    assert line.endswith("tasks[0]: missing required field 'deadline'")
    assert "__init__" not in line and "positional" not in line


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"splitcbf {__version__}"


def test_top_level_help_lists_every_command_in_plain_text(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":class:" not in out  # no reStructuredText
    lines = out.splitlines()
    for command in ("simulate", "train", "evaluate", "compare", "scenarios", "scenario"):
        (line,) = [ln for ln in lines if ln.split()[:1] == [command]]
        assert len(line.split()) > 2  # the command and its one-line help on one line


def undocumented(parser):
    return [a.option_strings for a in parser._actions if a.option_strings and not a.help]


def test_every_flag_of_every_command_has_help(capsys):
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert undocumented(sub.choices["simulate"]) == []
    seed = next(a for a in sub.choices["simulate"]._actions if "--seed" in a.option_strings)
    assert "--randomize" in seed.help  # says that the seed only matters with --randomize
    pytest.importorskip("stable_baselines3")
    from splitcbf_env.training import evaluate, train

    for add in (train.build_parser, evaluate.add_evaluate_args, evaluate.add_compare_args):
        assert undocumented(add(argparse.ArgumentParser())) == []


def test_scenarios_pluralizes(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert len(out.splitlines()) == len(BUILTIN_SCENARIOS)
    paper = next(line for line in out.splitlines() if line.startswith("paper_s2"))
    assert "1 task," in paper and "1 obstacle," in paper and "0 targets" in paper
    assert "1 tasks" not in out and "1 obstacles" not in out


def test_command_summaries_keep_their_names(capsys):
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    sweep = sub.choices["sweep"].get_default("summary")
    assert sweep.startswith("Monte-Carlo") and "(Clopper-Pearson)" in sweep
    assert "(SB3; RLlib" in sub.choices["train"].get_default("summary")


def test_table_lists_failures_and_warning_times(capsys, tmp_path):
    path = tmp_path / "late.toml"
    toml = builtin_toml("paper_s1").replace("deadline = 15.0", "deadline = 0.5")
    path.write_text(toml.replace("horizon = 20.0", "horizon = 1.0"))
    argv = ["simulate", "--scenario", str(path), "--fail", "1@0.5", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 0
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: tasks[0] cannot be reached"), err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    warned = summary["tasks"][0]["warning_at"]
    lines = captured.out.splitlines()
    assert lines[0].split()[-2:] == ["warned", "(s)"]
    assert warned is not None and lines[1].split()[-1] == f"{warned:.2f}"
    assert "failures: robot 1 at 0.50 s" in lines
