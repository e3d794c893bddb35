"""The resdob CLI: help on every subcommand, exit 2 on bad input, JSON last line."""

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
