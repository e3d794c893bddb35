"""``resdob hil run`` / ``resdob hil replay`` through the real CLI entry point."""

from __future__ import annotations

import json

from resdob.app.cli import main
from resdob.hil.log import read_log


def test_run_emulated_records_and_replays(tmp_path, capsys) -> None:
    path = tmp_path / "run.mcap"
    code = main(
        [
            "hil",
            "--json",
            "run",
            "--interface",
            "virtual",
            "--emulate",
            "--method",
            "res-dob-cbf",
            "--duration",
            "5",
            "--record",
            str(path),
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "commute time" in out and "violations per trip" in out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["steps"] == 500 and summary["trips"] >= 1 and summary["violation_steps"] == 0
    log = read_log(path)
    assert log.complete and log.meta("method_config")["method"] == "res-dob-cbf"
    assert main(["hil", "replay", str(path), "--check"]) == 0


def test_run_refuses_a_real_bus_without_arm(capsys) -> None:
    code = main(["hil", "run", "--interface", "socketcan", "--channel", "can0", "--duration", "1"])
    assert code == 2
    assert "--arm" in capsys.readouterr().err


def test_emulate_needs_the_virtual_bus(capsys) -> None:
    code = main(["hil", "run", "--interface", "socketcan", "--emulate", "--arm", "--duration", "1"])
    assert code == 2 and "virtual" in capsys.readouterr().err


def test_bad_options_are_rejected(capsys) -> None:
    assert main(["hil", "run", "--emulate", "--duration", "0"]) == 2
    assert main(["hil", "run", "--emulate", "--rate-hz", "500", "--duration", "1"]) == 2
    assert main(["hil", "replay", "/nonexistent/file.mcap"]) == 2
    assert main(["hil", "run", "--emulate", "--controller-id", "3", "--duration", "1"]) == 2
    assert "controller" in capsys.readouterr().err


def test_run_with_a_checkpoint_policy_trains_on_the_car(policy_checkpoint, capsys) -> None:
    args = ["hil", "--json", "run", "--emulate", "--duration", "2.5", "--policy", f"checkpoint:{policy_checkpoint}"]
    assert main([*args, "--train", "--update-every", "50", "--train-every", "10"]) == 0
    out = capsys.readouterr().out
    assert "PPO-Lagrangian updates 2/2 (inline)" in out and "multiplier" in out and "commute time" in out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["learning"]["policy"]["updates"] == 2 and summary["learning"]["residual"]["updates"] > 0
    # bad checkpoints and --train without one are clear errors (exit 2), before anything drives
    assert main(["hil", "run", "--emulate", "--duration", "1", "--policy", "checkpoint:/nonexistent.pt"]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["hil", "run", "--emulate", "--duration", "1", "--train"]) == 2
    assert "needs a learnt policy" in capsys.readouterr().err


def test_a_tampered_policy_checkpoint_never_runs_on_the_car(tmp_path, capsys) -> None:
    """``--policy checkpoint:`` refuses a payload checkpoint before the bus opens, armed or not."""
    from tests.learning.test_checkpoint import write_tampered_checkpoint

    marker = tmp_path / "payload-ran"
    evil = write_tampered_checkpoint(tmp_path / "evil.pt", marker)
    assert main(["hil", "run", "--emulate", "--duration", "1", "--policy", f"checkpoint:{evil}"]) == 2
    assert "refused: it names code outside the checkpoint allow-list" in capsys.readouterr().err
    assert not marker.exists()
