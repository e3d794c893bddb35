"""Replay and --check on the CI logs, on fresh runs, and on tampered logs that must fail."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from resdob.app.cli import main
from resdob.firmware_bridge import CanFrame, Codec
from resdob.hil.emulator import FaultPlan
from resdob.hil.harness import HarnessConfig
from resdob.hil.log import SCHEMAS, LogReadError, McapRecorder, read_log
from resdob.hil.replay import check_log, replay_log
from resdob.hil.session import SessionSpec, run_session

CI_LOGS = sorted((Path(__file__).resolve().parents[2] / "ci" / "logs").glob("*.mcap"))


def test_ci_logs_exist_and_are_small() -> None:
    names = {p.name for p in CI_LOGS}
    assert {"commute_res_dob_cbf.mcap", "dropout_res_dob_cbf.mcap"} <= names
    for p in CI_LOGS:
        assert p.stat().st_size <= 2 * 1024 * 1024, p


@pytest.mark.parametrize("path", CI_LOGS, ids=[p.stem for p in CI_LOGS])
def test_ci_log_replays_and_passes_check(path: Path) -> None:
    report = check_log(path)
    assert report.ok, report.failures
    assert report.steps > 500 and all(report.checks.values())
    assert report.max_diff["u"] <= 1e-9 and report.max_diff["d_hat"] <= 1e-9


def test_dropout_log_has_the_watchdog_reaction() -> None:
    path = next(p for p in CI_LOGS if p.name == "dropout_res_dob_cbf.mcap")
    report = check_log(path)
    assert report.stats["stale_episodes"] == 1
    log = read_log(path)
    kinds = [m.data["kind"] for m in log.messages("/hil/events")]
    assert "estop:stale_telemetry" in kinds and "estop_cleared" in kinds


def test_cli_replay_check_exit_codes(tmp_path, capsys) -> None:
    path = next(p for p in CI_LOGS if p.name == "commute_res_dob_cbf.mcap")
    assert main(["hil", "replay", str(path), "--check"]) == 0
    assert "replay: OK" in capsys.readouterr().out
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:300_000])
    assert main(["hil", "replay", str(cut), "--check"]) == 2
    err = capsys.readouterr().err
    assert "truncated or corrupt" in err and "readable up to byte" in err


def _rewrite(src: Path, dst: Path, edit) -> None:
    """Copy a log message by message through ``edit(topic, data) -> data | None`` (None drops it)."""
    log = read_log(src)
    meta = {k: json.loads(v) for k, v in log.metadata["resdob"].items()}
    with McapRecorder(dst, meta) as rec:
        for m in log.iter_all():
            data = edit(m.topic, dict(m.data))
            if data is not None and m.topic in SCHEMAS:
                data.pop("t_ns", None)
                rec.write(m.topic, m.log_time_ns, data)


def test_check_fails_when_the_log_disagrees_with_the_replay(tmp_path) -> None:
    src = next(p for p in CI_LOGS if p.name == "commute_res_dob_cbf.mcap")
    bad = tmp_path / "bad_u.mcap"

    def edit(topic, data):
        if topic == "/hil/filtered_action" and data["step"] == 700:
            data["u"] = [data["u"][0] + 0.01, data["u"][1]]
        return data

    _rewrite(src, bad, edit)
    report = replay_log(bad)
    assert not report.ok and report.max_diff["u"] == pytest.approx(0.01, rel=1e-6)
    assert main(["hil", "replay", str(bad)]) == 1


def test_check_fails_when_the_watchdog_did_not_react(tmp_path) -> None:
    src = next(p for p in CI_LOGS if p.name == "dropout_res_dob_cbf.mcap")
    bad = tmp_path / "no_brake.mcap"
    brake_id = Codec().bus_id("VESC_SET_CURRENT_BRAKE")
    rpm = Codec().encode("VESC_SET_RPM", {"erpm": 4614})

    def edit(topic, data):
        if topic == "/can/tx" and data["id"] == brake_id and data["extended"]:
            # pretend the harness kept driving instead of braking
            return {**CanFrame(rpm.arbitration_id, rpm.data, True, data["t_ns"]).to_json()}
        return data

    _rewrite(src, bad, edit)
    report = check_log(bad)
    assert not report.checks["stale_reaction"] and not report.checks["never_drove_stale"]
    assert not report.checks["estop_respected"]
    assert any("stale" in f for f in report.failures)


def test_check_fails_on_a_barrier_violation_while_feasible(tmp_path) -> None:
    src = next(p for p in CI_LOGS if p.name == "commute_res_dob_cbf.mcap")
    bad = tmp_path / "bad_h.mcap"

    def edit(topic, data):
        if topic == "/hil/barriers" and data["step"] == 300:
            data["h"] = [-0.5, *data["h"][1:]]
        return data

    _rewrite(src, bad, edit)
    report = check_log(bad)
    assert not report.checks["barriers"] and not report.checks["replay_matches"]


def test_not_a_resdob_log(tmp_path) -> None:
    from resdob.core import ResdobError

    p = tmp_path / "plain.mcap"
    with McapRecorder(p) as rec:
        rec.write("/hil/events", 0, {"kind": "x", "detail": ""})
    with pytest.raises(ResdobError, match="metadata"):
        replay_log(p)
    with pytest.raises(LogReadError):
        p.write_bytes(p.read_bytes()[:-40])
        replay_log(p)


def test_fresh_faulty_run_round_trips(tmp_path) -> None:
    spec = SessionSpec(
        duration_s=3.0,
        faults=FaultPlan(dropout_s=(1.0, 1.2), unknown_id_s=(0.5, 0.7)),
        harness=HarnessConfig(latch_estop=True),
    )
    summary = run_session(spec, tmp_path / "run.mcap")
    assert summary["harness"]["estop_reason"] == "stale_telemetry"
    report = check_log(tmp_path / "run.mcap")
    assert report.ok, report.failures
    assert report.stats["stale_episodes"] == 1


@pytest.mark.parametrize("name", ["dropout_res_dob_cbf.mcap", "faults_dob_cbf.mcap"])
def test_harness_fed_from_the_mcap_transport_sends_the_same_frames(name: str) -> None:
    """The logged frames, replayed through the mcap transport plugin into a fresh harness
    at the logged period times, make it send exactly the logged commands."""
    from resdob.core import ManualClock, config_from_dict
    from resdob.hil.harness import Harness
    from resdob.hil.methods import build_method, method_config_from_dict
    from resdob.hil.task import CommuteTask
    from resdob.hil.transport import McapReplayTransport

    path = next(p for p in CI_LOGS if p.name == name)
    clock = ManualClock(0)
    tr = McapReplayTransport(path, clock=clock)
    log = tr.log
    task = CommuteTask()
    hcfg = config_from_dict(HarnessConfig, log.meta("harness_config"))
    method = build_method(method_config_from_dict(log.meta("method_config"), hcfg.period_ns), hcfg.period_ns, task)
    harness = Harness(tr, method, clock, hcfg, task=task)
    for m in log.messages("/hil/timing"):
        clock.set(m.log_time_ns)
        harness.step()
    logged = [CanFrame.from_json(m.data) for m in log.messages("/can/tx")]
    # the recorded run also sent its shutdown frames after the last period
    assert tr.sent == logged[: len(tr.sent)] and len(logged) - len(tr.sent) == 4
    assert tr.remaining == 0
