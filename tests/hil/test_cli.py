"""``resdob hil run`` / ``resdob hil replay`` through the real CLI entry point."""

from __future__ import annotations

import json

import pytest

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


def _start_and_wait_for(args: list[str], line: str, timeout_s: float = 180.0):
    """Start ``python -m resdob ARGS`` and return once it prints ``line`` (an event it reports, not a sleep)."""
    import subprocess
    import sys
    import threading

    proc = subprocess.Popen(
        [sys.executable, "-m", "resdob", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    seen = threading.Event()
    lines: list[str] = []

    def reader() -> None:
        assert proc.stdout is not None
        for ln in proc.stdout:
            lines.append(ln)
            if line in ln:
                seen.set()
        seen.set()  # EOF: the process ended without printing it

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    if not seen.wait(timeout_s) or not any(line in ln for ln in lines):
        proc.kill()
        proc.wait(timeout=30)
        err = proc.stderr.read() if proc.stderr is not None else ""
        raise AssertionError(f"never printed {line!r}; stdout {lines[-5:]}, stderr {err[-2000:]}")
    return proc, lines, thread


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_a_stop_signal_brakes_sends_estop_and_finishes_the_log(tmp_path, sig: str) -> None:
    import signal

    from resdob.firmware_bridge import HOST_TX, CanFrame, Codec
    from resdob.hil.replay import check_log

    path = tmp_path / "sig.mcap"
    proc, lines, reader = _start_and_wait_for(
        ["hil", "--json", "run", "--emulate", "--duration", "3600", "--record", str(path)], "loop running"
    )
    try:
        proc.send_signal(getattr(signal, sig))
        proc.wait(timeout=120)
        reader.join(timeout=30)  # every line the run printed
        err = proc.stderr.read() if proc.stderr is not None else ""
    finally:
        if proc.poll() is None:
            proc.kill()
    signum = int(getattr(signal, sig))
    assert proc.returncode == 128 + signum, err
    summary = json.loads(lines[-1])
    assert summary["interrupted"] == sig and summary["exit_code"] == 128 + signum
    log = read_log(path)  # finished: footer and all
    assert log.complete
    shutdown = [m.data for m in log.messages("/hil/events") if m.data["kind"] == "shutdown"]
    assert [e["detail"] for e in shutdown] == [f"signal {sig}"]
    car = Codec(accept=HOST_TX)
    last = [car.decode(CanFrame.from_json(m.data)) for m in log.messages("/can/tx")[-4:]]
    assert [d.name for d in last] == ["VESC_SET_CURRENT_BRAKE", "SERVO_CMD", "ESTOP", "HOST_HEARTBEAT"]
    assert last[2]["engaged"] == 1
    rep = check_log(path)  # the last step is complete: every record it needs is there
    assert rep.ok, rep.failures


def test_a_failed_bus_start_leaves_an_existing_log_intact(tmp_path, capsys) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"yesterday's log")
    args = ["hil", "run", "--interface", "no-such-interface-xyz", "--channel", "can9", "--arm"]
    assert main([*args, "--duration", "1", "--record", str(path)]) == 2
    assert "cannot open CAN interface" in capsys.readouterr().err
    assert path.read_bytes() == b"yesterday's log" and list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize(
    "extra",
    [
        ["--duration", "inf"],
        ["--duration", "1e30"],
        ["--duration", "nan"],
        ["--duration", "-1"],
        ["--stale-timeout-ms", "1e308"],
        ["--stale-timeout-ms", "nan"],
        ["--fault-flood-frames", "100000000"],
        ["--fault-delay-ms", "inf"],
        ["--fault-delay-s", "1", "inf"],
        ["--fault-flood-at-s", "1e300"],
        ["--max-speed-mps", "0"],
        ["--deadline-budget", "-1"],
        ["--update-every", "100000000000"],
        ["--record", "/proc/resdob-run.mcap"],
        ["--record", "DIR"],
    ],
    ids=lambda a: " ".join(a),
)
def test_every_bad_number_or_output_is_one_line_and_exit_2(tmp_path, capsys, extra: list[str]) -> None:
    extra = [str(tmp_path) if a == "DIR" else a for a in extra]
    assert main(["hil", "run", "--emulate", "--duration", "1", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("resdob hil: error:"), err
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("extra", [["--tolerance", "nan"], ["--tolerance", "-1"], ["--barrier-tol", "inf"]])
def test_replay_tolerances_are_checked(capsys, extra: list[str]) -> None:
    from pathlib import Path

    log = Path(__file__).resolve().parents[2] / "ci" / "logs" / "commute_res_dob_cbf.mcap"
    assert main(["hil", "replay", str(log), "--check", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "tolerance" in err, err
