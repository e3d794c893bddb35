"""MCAP recording: zstd chunks, JSON schemas, integer-ns times; truncation and crash safety."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import pytest
from mcap.reader import make_reader

from resdob.core import ResdobError
from resdob.firmware_bridge import CanFrame
from resdob.hil.log import SCHEMAS, LogReadError, McapRecorder, as_float, read_log


def _write(path, n: int = 300, **kw) -> None:
    with McapRecorder(path, {"method": "test", "rate_hz": 100.0}, **kw) as rec:
        for k in range(n):
            t = k * 10_000_000
            rec.write("/hil/state", t, {"step": k, "x": [float(k), 0.0, 0.0, 0.0, 0.0, 0.0], "names": []})
            rec.write("/hil/dob", t, {"step": k, "d_hat": [0.0] * 6, "bound": math.inf, "fault": None})
            rec.frame("rx", CanFrame(0x212, bytes(7), False, t))


def test_round_trip_and_format(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    _write(path)
    log = read_log(path)
    assert log.complete and log.error is None
    assert log.meta("method") == "test" and log.meta("rate_hz") == 100.0
    states = log.messages("/hil/state")
    assert len(states) == 300 and states[7].log_time_ns == 70_000_000 and states[7].data["x"][0] == 7.0
    assert as_float(log.messages("/hil/dob")[0].data["bound"]) == math.inf
    assert CanFrame.from_json(log.messages("/can/rx")[3].data).t_ns == 30_000_000
    # the standard reader agrees: zstd chunks, JSON schemas, json messages
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 900
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        topics = {c.topic for c in summary.channels.values()}
        assert topics == set(SCHEMAS)
        for s in summary.schemas.values():
            assert json.loads(s.data)["type"] == "object"


def test_unknown_topic_rejected(tmp_path) -> None:
    from resdob.core import ResdobError

    with McapRecorder(tmp_path / "x.mcap") as rec, pytest.raises(ResdobError):
        rec.write("/nope", 0, {})


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95])
def test_truncated_log_error_says_how_far(tmp_path, keep: float) -> None:
    path = tmp_path / "run.mcap"
    _write(path, flush_interval_ns=200_000_000)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(LogReadError) as err:
        read_log(cut)
    e = err.value
    assert e.size == int(len(data) * keep) and 0 < e.offset <= e.size
    assert f"up to byte {e.offset} of {e.size}" in str(e) and f"{e.messages_read} messages" in str(e)
    partial = read_log(cut, strict=False)
    assert partial.error is not None and not partial.complete
    assert partial.message_count == e.messages_read
    # everything up to the last complete chunk is there, in order, with nothing invented
    xs = [m.data["x"][0] for m in partial.messages("/hil/state")]
    assert xs == [float(k) for k in range(len(xs))]
    if keep >= 0.6:
        assert len(xs) > 50


def test_corrupt_chunk_is_detected(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    _write(path, flush_interval_ns=200_000_000)
    data = bytearray(path.read_bytes())
    # flip a byte inside the compressed records of the chunk nearest the middle of the file
    # (chunk record: ... compression "zstd" as u32 length + bytes, then u64 length + records)
    marks = [i for i in range(len(data)) if data[i : i + 8] == b"\x04\x00\x00\x00zstd"]
    assert len(marks) >= 2
    mid = min(marks, key=lambda i: abs(i - len(data) // 2))
    data[mid + 8 + 8 + 20] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match="truncated or corrupt") as err:
        read_log(bad)
    assert err.value.messages_read < 900


def test_not_an_mcap_file(tmp_path) -> None:
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"hello world, not mcap")
    with pytest.raises(LogReadError, match="readable up to byte 0"):
        read_log(p)


_CRASH = textwrap.dedent(
    """
    import os, sys
    from resdob.hil.log import McapRecorder
    rec = McapRecorder(sys.argv[1], {"method": "crash"}, flush_interval_ns=100_000_000)
    for k in range(1000):
        rec.write("/hil/state", k * 10_000_000, {"step": k, "x": [float(k)], "names": []})
    os._exit(3)  # no close(): like a segfault or kill -9
    """
)

_INTERRUPT = textwrap.dedent(
    """
    import sys
    from resdob.hil.log import McapRecorder
    with McapRecorder(sys.argv[1], {"method": "ctrl-c"}) as rec:
        try:
            for k in range(1000):
                rec.write("/hil/state", k * 10_000_000, {"step": k, "x": [float(k)], "names": []})
                if k == 500:
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            pass
    """
)


def test_crash_leaves_everything_up_to_the_last_chunk(tmp_path) -> None:
    path = tmp_path / "crash.mcap"
    path.write_bytes(b"an earlier log of the same name")
    proc = subprocess.run([sys.executable, "-c", _CRASH, str(path)], capture_output=True, timeout=60)
    assert proc.returncode == 3, proc.stderr
    # the recording went to a new file: the earlier log is intact, the crashed one sits beside it
    assert path.read_bytes() == b"an earlier log of the same name"
    (partial,) = tmp_path.glob("crash.mcap.*.partial")
    with pytest.raises(LogReadError, match="did not finish"):
        read_log(partial)
    log = read_log(partial, strict=False)
    xs = [m.data["x"][0] for m in log.messages("/hil/state")]
    # flushed every 100 ms of log time: at most ~10 messages (plus the open chunk) lost
    assert len(xs) >= 980 and xs == [float(k) for k in range(len(xs))]
    assert log.meta("method") == "crash"


def test_recording_replaces_the_target_only_when_kept(tmp_path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"old")
    rec = McapRecorder(path, {"method": "x"})
    rec.write("/hil/state", 0, {"step": 0, "x": [1.0], "names": []})
    assert path.read_bytes() == b"old" and rec.partial_path.exists()  # nothing replaced while recording
    rec.close(keep=False)  # a run that never started
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]
    with McapRecorder(path, {"method": "y"}) as rec:
        rec.write("/hil/state", 0, {"step": 0, "x": [2.0], "names": []})
    assert read_log(path).meta("method") == "y" and list(tmp_path.iterdir()) == [path]
    assert path.stat().st_mode & 0o777 == 0o644  # not mkstemp's owner-only mode


@pytest.mark.parametrize("target", ["dir", "/proc/resdob-test.mcap", "/proc/self/no/such/dir/x.mcap"])
def test_recording_into_a_directory_or_an_unwritable_place_is_a_clear_error(tmp_path, target) -> None:
    with pytest.raises(ResdobError, match="cannot record to"):
        McapRecorder(tmp_path if target == "dir" else target)


def test_ctrl_c_finishes_the_file(tmp_path) -> None:
    path = tmp_path / "int.mcap"
    proc = subprocess.run([sys.executable, "-c", _INTERRUPT, str(path)], capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    log = read_log(path)
    assert log.complete and len(log.messages("/hil/state")) == 501
