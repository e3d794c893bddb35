"""Standard CAN tools: DBC per controller id, candump/ASC/BLF export, decoding with extended ids, replay."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from resdob.app.cli import main
from resdob.core import InvalidInputError
from resdob.firmware_bridge import CAR_TX, HOST_TX, CanFrame, Codec
from resdob.hil.canlog import FORMATS, decode_can_log, export_can, read_can_log
from resdob.hil.log import read_log

CI_LOG = Path(__file__).resolve().parents[2] / "ci" / "logs" / "commute_res_dob_cbf.mcap"  # an old-format log


def _mcap_frames(path: Path) -> list[CanFrame]:
    log = read_log(path)
    msgs = sorted(log.messages("/can/rx") + log.messages("/can/tx"), key=lambda m: m.log_time_ns)
    return [CanFrame.from_json(m.data) for m in msgs]


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_export_keeps_every_frame_and_its_id_format(tmp_path, fmt) -> None:
    out = tmp_path / f"bus{FORMATS[fmt]}"
    n = export_can(CI_LOG, out, fmt)
    want = _mcap_frames(CI_LOG)
    got = read_can_log(out)
    assert n == len(want) == len(got)
    assert [(f.arbitration_id, f.is_extended_id, f.data) for f in want] == [
        (g.frame.arbitration_id, g.frame.is_extended_id, g.frame.data) for g in got
    ]
    assert any(g.frame.is_extended_id and g.frame.arbitration_id <= 0x7FF for g in got)  # SET_RPM 0x300
    t0 = want[0].t_ns
    assert max(abs(g.frame.t_ns - (w.t_ns - t0)) for g, w in zip(got, want, strict=True)) <= 1_000  # µs resolution


def test_candump_export_writes_8_digit_extended_ids(tmp_path) -> None:
    out = tmp_path / "bus.log"
    export_can(CI_LOG, out)
    lines = out.read_text().splitlines()
    assert any(" 00000300#" in ln for ln in lines) and any(" 00000200#" in ln for ln in lines)
    assert any(" 212#" in ln for ln in lines)  # POSE stays an 11-bit id


def _cantools_decode(dbc: Path, log: Path) -> str:
    return subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(dbc)],
        stdin=log.open(),
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout


def test_cantools_decode_reads_an_exported_candump_log(tmp_path) -> None:
    log = tmp_path / "bus.log"
    export_can(CI_LOG, log)
    compat = tmp_path / "compat.dbc"
    assert main(["hil", "dbc", "--cantools-decode-compat", "-o", str(compat)]) == 0
    out = _cantools_decode(compat, log)
    assert "VESC_SET_RPM(erpm:" in out and "VESC_SET_CURRENT_BRAKE(current:" in out
    assert "VESC_STATUS(" in out and "POSE(" in out and "Unknown frame id" not in out
    # why the compat DBC exists: with the true DBC cantools takes 0x300 for an 11-bit id
    true_dbc = tmp_path / "true.dbc"
    assert main(["hil", "dbc", "-o", str(true_dbc)]) == 0
    assert "Unknown frame id 768 (0x300)" in _cantools_decode(true_dbc, log)


def test_decode_can_keeps_the_extended_flag(tmp_path, capsys) -> None:
    log = tmp_path / "bus.log"
    export_can(CI_LOG, log)
    decoded = list(decode_can_log(log, Codec().bus_database()))
    assert decoded and all(d.name is not None and d.error is None for d in decoded)
    names = {d.name for d in decoded}
    assert {"VESC_SET_RPM", "VESC_SET_CURRENT_BRAKE", "VESC_STATUS", "POSE", "ESTOP"} <= names
    assert main(["hil", "--json", "decode-can", str(log), "--limit", "2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 3 and " :: " in out[0]
    assert '"unknown"' not in out[-1] and '"VESC_SET_RPM"' in out[-1]
    # a standard frame with a VESC number is not a VESC frame
    std = tmp_path / "std.log"
    std.write_text("(1.000000) can0 300#00001039\n")
    (only,) = decode_can_log(std, Codec().bus_database())
    assert only.name is None and "unknown standard id 0x300" in only.line()


def test_dbc_for_another_controller_id(tmp_path) -> None:
    path = tmp_path / "c5.dbc"
    assert main(["hil", "dbc", "--controller-id", "5", "-o", str(path)]) == 0
    db = cantools.database.load_file(path, strict=True)
    codec = Codec(controller_id=5)
    for name in HOST_TX + CAR_TX:
        msg = db.get_message_by_name(name)
        assert msg.frame_id == codec.bus_id(name) and msg.is_extended_frame == codec.message(name).is_extended_frame
    frame = codec.encode("VESC_SET_RPM", {"erpm": 4614.0})
    msg = db.get_message_by_frame_id(frame.arbitration_id, force_extended_id=frame.is_extended_id)
    assert msg.name == "VESC_SET_RPM" and msg.decode(frame.data)["erpm"] == codec.decode(frame)["erpm"]
    # ids 0x10-0x13 put SET_CURRENT_BRAKE on an 11-bit project id: no compat DBC for them
    with pytest.raises(InvalidInputError, match="0x210"):
        Codec(controller_id=0x10).dbc_text(cantools_decode_compat=True)


def test_replay_of_a_candump_log_through_the_harness(tmp_path) -> None:
    log = tmp_path / "bus.log"
    export_can(CI_LOG, log)
    rec = tmp_path / "rerun.mcap"
    assert main(["hil", "replay", str(log), "--check", "--record", str(rec)]) == 0
    rerun = read_log(rec)
    assert rerun.meta("can_log") == "bus.log" and len(rerun.messages("/hil/state")) > 1000
    first = read_can_log(log)[0].timestamp_s
    assert rerun.meta("log_time_offset_ns") == round(first * 1e9)
    asc = tmp_path / "bus.asc"
    export_can(CI_LOG, asc)
    assert main(["hil", "replay", str(asc)]) == 0
    # the wrong controller id leaves no car frame to drive with: a clear error
    assert main(["hil", "replay", str(log), "--controller-id", "7"]) == 2


def test_bad_can_inputs_exit_2(tmp_path, capsys) -> None:
    for name, content in (("bad.log", b"this is not candump\n"), ("bad.blf", b"garbage"), ("bad.asc", b"nonsense\n")):
        (tmp_path / name).write_bytes(content)
        assert main(["hil", "decode-can", str(tmp_path / name)]) == 2, name
        assert main(["hil", "replay", str(tmp_path / name)]) == 2, name
    good = tmp_path / "good.log"
    export_can(CI_LOG, good)
    assert main(["hil", "replay", str(good), "--method", "bogus"]) == 2
    assert main(["hil", "decode-can", str(tmp_path / "missing.log")]) == 2
    assert main(["hil", "decode-can", str(tmp_path / "x.txt")]) == 2
    assert main(["hil", "dbc", "--controller-id", "256"]) == 2
    assert main(["hil", "export-can", str(CI_LOG), "-o", str(tmp_path / "x.txt"), "--format", "log"]) == 0
    err = capsys.readouterr().err
    assert "cannot read as a CAN log" in err and "no CAN frames" in err and "unknown method 'bogus'" in err
    assert "no such CAN log" in err and "controller id must be 0..255" in err


def test_virtual_bus_without_the_emulator_is_an_error(capsys) -> None:
    assert main(["hil", "run", "--interface", "virtual", "--duration", "1"]) == 2
    assert "--emulate" in capsys.readouterr().err
