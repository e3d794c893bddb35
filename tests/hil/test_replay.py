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
        clock.set(int(m.data["t_ns"]))  # the harness clock (log times are on the wall clock)
        harness.step()
    logged = [CanFrame.from_json(m.data) for m in log.messages("/can/tx")]
    # the recorded run also sent its shutdown frames after the last period
    assert tr.sent == logged[: len(tr.sent)] and len(logged) - len(tr.sent) == 4
    assert tr.remaining == 0


def _commute() -> Path:
    return next(p for p in CI_LOGS if p.name == "commute_res_dob_cbf.mcap")


def _raw_log(dst: Path, meta: dict[str, str], messages: list[tuple[str, int, bytes]]) -> Path:
    """An MCAP file written byte by byte as given: metadata strings and payloads are not cleaned."""
    from mcap.writer import CompressionType, Writer

    with open(dst, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="resdob-hil", library="test")
        ids: dict[str, int] = {}
        for topic, t, data in messages:
            if topic not in ids:
                sid = w.register_schema(name=topic, encoding="jsonschema", data=b"{}")
                ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
            w.add_message(ids[topic], log_time=t, data=data, publish_time=t)
        w.add_metadata("resdob", meta)
        w.finish()
    return dst


def _meta_of(path: Path) -> dict[str, str]:
    return dict(read_log(path).metadata["resdob"])


def _one_line_exit_2(capsys, args: list[str], expect: str) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err and "Traceback" not in err, err


def test_wrong_types_in_the_stored_config_are_one_line_errors(tmp_path, capsys) -> None:
    meta = _meta_of(_commute())
    for i, bad in enumerate(
        ['"not a dict"', '{"method": 5}', '{"alphas": "x"}', json.dumps({"rate_hz": "fast"}), "[1, 2]"]
    ):
        key = "harness_config" if "rate_hz" in bad else "method_config"
        path = _raw_log(tmp_path / f"cfg{i}.mcap", {**meta, key: bad}, [("/hil/timing", 0, b'{"step":0}')])
        _one_line_exit_2(capsys, ["hil", "replay", str(path), "--check"], str(path))


def test_non_json_metadata_bad_frames_and_deep_nesting_are_one_line_errors(tmp_path, capsys) -> None:
    meta = _meta_of(_commute())
    path = _raw_log(tmp_path / "meta.mcap", {**meta, "method_config": "{not json"}, [])
    _one_line_exit_2(capsys, ["hil", "replay", str(path)], "not valid JSON")
    # the commute log with one rx frame's payload made non-hex, and one state nested 100 000 deep
    src = read_log(_commute())
    msgs = [(m.topic, m.log_time_ns, m._raw) for m in src.iter_all()]
    i = next(j for j, m in enumerate(msgs) if m[0] == "/can/rx")
    frame = json.loads(msgs[i][2])
    msgs[i] = ("/can/rx", msgs[i][1], json.dumps({**frame, "data": "zz"}).encode())
    _raw_log(tmp_path / "hex.mcap", dict(src.metadata["resdob"]), msgs)
    _one_line_exit_2(capsys, ["hil", "replay", str(tmp_path / "hex.mcap"), "--check"], "not a CAN frame")
    j = next(j for j, m in enumerate(msgs) if m[0] == "/hil/state")
    msgs[j] = ("/hil/state", msgs[j][1], b"[" * 100_000 + b"]" * 100_000)
    _raw_log(tmp_path / "deep.mcap", dict(src.metadata["resdob"]), msgs)
    _one_line_exit_2(capsys, ["hil", "replay", str(tmp_path / "deep.mcap")], "corrupt message")


@pytest.mark.parametrize(
    ("topic", "field", "value"),
    [
        ("/hil/state", "x", "abc"),
        ("/hil/state", "x", [1.0, 2.0]),
        ("/hil/filtered_action", "feasible", "yes"),
        ("/hil/dob", "bound", [1]),
        ("/hil/timing", "step", 1.5),
        ("/hil/barriers", "h", [[1.0]]),
    ],
)
def test_mistyped_fields_are_one_line_errors(tmp_path, capsys, topic: str, field: str, value) -> None:
    bad = tmp_path / "typed.mcap"

    def edit(t, data):
        if t == topic and data.get("step") == 5:
            data[field] = value
        return data

    _rewrite(_commute(), bad, edit)
    _one_line_exit_2(capsys, ["hil", "replay", str(bad), "--check"], topic)


def test_missing_records_fail_the_check(tmp_path, capsys) -> None:
    """Deleting the barrier records of a violating log must not make it pass."""
    bad = tmp_path / "hidden.mcap"

    def edit(topic, data):
        if topic == "/hil/barriers":
            return None
        if topic == "/hil/filtered_action" and data["step"] == 300:
            data["feasible"] = True
        return data

    _rewrite(_commute(), bad, edit)
    report = check_log(bad)
    assert not report.ok and not report.checks["records_complete"]
    assert any("no /hil/barriers record" in f for f in report.failures)
    assert main(["hil", "replay", str(bad), "--check"]) == 1
    capsys.readouterr()
    gap = tmp_path / "gap.mcap"
    _rewrite(_commute(), gap, lambda t, d: None if t == "/hil/timing" and 100 <= d["step"] < 110 else d)
    report = check_log(gap)
    assert not report.checks["records_complete"]
    assert any("no /hil/timing record" in f for f in report.failures)


def test_a_log_with_no_steps_is_refused(tmp_path, capsys) -> None:
    empty = tmp_path / "empty.mcap"
    _rewrite(_commute(), empty, lambda t, d: None if t.startswith("/hil/") else d)
    _one_line_exit_2(capsys, ["hil", "replay", str(empty), "--check"], "no control steps")


def test_a_compression_bomb_is_refused_before_it_inflates(tmp_path, capsys) -> None:
    from mcap.writer import CompressionType, Writer

    assert read_log(_commute(), max_decompressed_bytes=10 * 2**20).message_count > 0
    with pytest.raises(LogReadError, match="refused before inflating"):
        read_log(_commute(), max_decompressed_bytes=1_000_000)
    bomb = tmp_path / "bomb.mcap"
    with open(bomb, "wb") as fh:
        w = Writer(fh, chunk_size=128 * 2**20, compression=CompressionType.ZSTD)
        w.start(profile="resdob-hil", library="test")
        sid = w.register_schema(name="x", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/hil/events", message_encoding="json", schema_id=sid)
        w.add_message(cid, log_time=0, data=bytes(65 * 2**20), publish_time=0)  # 65 MiB of zeros
        w.finish()
    assert bomb.stat().st_size < 100_000
    _one_line_exit_2(capsys, ["hil", "replay", str(bomb)], "refused before inflating")
