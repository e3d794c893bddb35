"""The resdob CLI: help on every subcommand, exit 2 on bad input, JSON last line, shared options."""

import dataclasses
import json
import subprocess
import sys

import pytest

from resdob.app.cli import COMMANDS, main


@pytest.mark.parametrize("command", COMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert "--json" in capsys.readouterr().out


def test_unknown_argument_exits_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["perf", "--no-such-flag"])
    assert e.value.code == 2
    assert "unrecognized arguments" in capsys.readouterr().err


def test_unknown_perf_suite_is_a_clear_error_with_status_2(capsys):
    code = main(["perf", "--suite", "nope", "--json"])
    out = capsys.readouterr()
    assert code == 2
    summary = json.loads(out.out.strip().splitlines()[-1])
    assert summary["exit_code"] == 2 and "unknown perf suite" in summary["error"]
    assert "unknown perf suite" in out.err


def test_console_script_runs_as_a_module():
    proc = subprocess.run([sys.executable, "-m", "resdob", "--version"], capture_output=True, text=True, check=True)
    assert proc.stdout.startswith("resdob ")


def _options(*path: str) -> dict[str, tuple]:
    """``flag → (default, help, choices, nargs, type)`` of one (sub-)subcommand's parser."""
    import argparse

    from resdob.app.cli import build_parser

    parser = build_parser()
    for name in path:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[name]
    return {flag: (a.default, a.help, a.choices, a.nargs, a.type) for a in parser._actions for flag in a.option_strings}


def test_train_hil_run_and_verify_share_the_safety_options():
    train, hil_run, verify = _options("train"), _options("hil", "run"), _options("verify")
    safety = {f: v for f, v in train.items() if f.startswith("--safety-")}
    assert {"--safety-alphas", "--safety-dob-theta", "--safety-dob-period-steps", "--safety-gamma-cap"} <= set(safety)
    assert {f: hil_run[f] for f in safety} == safety
    assert {f: verify[f] for f in safety} == safety
    assert not any(f.startswith("--safety-") and f not in safety for f in (*hil_run, *verify))
    # the method and the residual model's settings are the same options too
    from resdob.learning import ResidualConfig

    shared = ["--method"] + [f"--residual-{f.name.replace('_', '-')}" for f in dataclasses.fields(ResidualConfig)]
    assert {f: hil_run[f] for f in shared} == {f: train[f] for f in shared}
    assert "(default: 5.0)" in safety["--safety-dob-theta"][1]
