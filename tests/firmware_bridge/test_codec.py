"""Codec tests: golden frames from the VESC spec, strict rejection, hypothesis round-trips."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.core import InvalidInputError
from resdob.firmware_bridge import (
    CAR_TX,
    HOST_TX,
    CanFrame,
    Codec,
    DriveCommand,
    FrameRejected,
    encode_drive,
    encode_estop,
    load_database,
)

GOLDEN = json.loads((Path(__file__).parent / "golden_frames.json").read_text())


@pytest.mark.parametrize("case", GOLDEN, ids=[f"{c['message']}-{i}" for i, c in enumerate(GOLDEN)])
def test_golden_frames_encode_and_decode(case: dict) -> None:
    codec = Codec(controller_id=case["controller_id"] or 0)
    frame = codec.encode(case["message"], case["signals"])
    assert frame.arbitration_id == case["id"]
    assert frame.is_extended_id == case["extended"]
    assert frame.data.hex() == case["data"], case["note"]
    dec = codec.decode(CanFrame(case["id"], bytes.fromhex(case["data"]), case["extended"], 5))
    assert dec.name == case["message"] and dec.t_ns == 5
    for k, v in case["signals"].items():
        assert dec[k] == pytest.approx(v, abs=1e-6)


def test_vesc_ids_follow_command_shift_controller() -> None:
    codec = Codec(controller_id=0x2A)
    assert codec.bus_id("VESC_SET_RPM") == (3 << 8) | 0x2A
    assert codec.bus_id("VESC_SET_CURRENT_BRAKE") == (2 << 8) | 0x2A
    assert codec.bus_id("VESC_STATUS") == (9 << 8) | 0x2A
    assert codec.bus_id("VESC_STATUS_5") == (27 << 8) | 0x2A
    assert codec.decode(CanFrame((9 << 8) | 0x2A, struct.pack(">ihh", 1, 2, 3), True)).controller_id == 0x2A


def test_dbc_is_big_endian_and_vesc_extended() -> None:
    db = load_database()
    for msg in db.messages:
        assert msg.is_extended_frame == msg.name.startswith("VESC_")
        for sig in msg.signals:
            assert sig.byte_order == "big_endian", (msg.name, sig.name)


def test_other_controller_and_unknown_ids_are_rejected() -> None:
    codec = Codec(controller_id=1)
    status_other = CanFrame((9 << 8) | 2, struct.pack(">ihh", 1, 2, 3), True)
    with pytest.raises(FrameRejected) as err:
        codec.decode(status_other)
    assert err.value.reason == "unknown_id"
    # same numeric id in the other id space is a different frame
    with pytest.raises(FrameRejected):
        codec.decode(CanFrame(codec.bus_id("POSE"), struct.pack(">hhhB", 1, 2, 3, 4), True))
    with pytest.raises(FrameRejected) as err:
        codec.decode(CanFrame(0x7FF, b"\x00", False))
    assert err.value.reason == "unknown_id"


def test_accept_list_rejects_frames_meant_for_the_other_side() -> None:
    host = Codec(accept=CAR_TX)
    car = Codec(accept=HOST_TX)
    rpm = car.encode("VESC_SET_RPM", {"erpm": 100})
    assert car.decode(rpm).name == "VESC_SET_RPM"
    with pytest.raises(FrameRejected) as err:
        host.decode(rpm)
    assert err.value.reason == "unknown_id"


@pytest.mark.parametrize("dlc", [0, 3, 5, 8])
def test_bad_dlc_rejected(dlc: int) -> None:
    codec = Codec()
    frame = CanFrame(codec.bus_id("VESC_SET_RPM"), bytes(dlc), True)
    with pytest.raises(FrameRejected) as err:
        codec.decode(frame)
    assert err.value.reason == "bad_dlc"


def test_nan_and_out_of_range_rejected_on_decode() -> None:
    codec = Codec()
    nan_imu = codec.encode("IMU", {"yaw_rate": math.nan, "accel_x": 0.0, "counter": 0}, allow_invalid=True)
    with pytest.raises(FrameRejected) as err:
        codec.decode(nan_imu)
    assert err.value.reason == "non_finite"
    inf_imu = CanFrame(nan_imu.arbitration_id, struct.pack(">fhB", math.inf, 0, 0), False)
    assert _reason(codec, inf_imu) == "non_finite"
    big_yaw = CanFrame(nan_imu.arbitration_id, struct.pack(">fhB", 1e6, 0, 0), False)
    assert _reason(codec, big_yaw) == "out_of_range"
    servo_over = CanFrame(codec.bus_id("SERVO_CMD"), struct.pack(">HB", 20000, 0), False)
    assert _reason(codec, servo_over) == "out_of_range"
    remote = CanFrame(codec.bus_id("POSE"), b"", False, is_remote_frame=True)
    assert _reason(codec, remote) == "remote_frame"


def _reason(codec: Codec, frame: CanFrame) -> str:
    with pytest.raises(FrameRejected) as err:
        codec.decode(frame)
    return err.value.reason


def test_encode_rejects_bad_values() -> None:
    codec = Codec()
    with pytest.raises(InvalidInputError, match="not finite"):
        codec.encode("VESC_SET_RPM", {"erpm": math.nan})
    with pytest.raises(InvalidInputError, match="outside"):
        codec.encode("SERVO_CMD", {"position": 1.5, "counter": 0})
    with pytest.raises(InvalidInputError, match="need signals"):
        codec.encode("POSE", {"x": 0.0})
    with pytest.raises(InvalidInputError):
        codec.encode("NOPE", {})
    with pytest.raises(InvalidInputError):
        Codec(controller_id=300)
    with pytest.raises(InvalidInputError):
        CanFrame(0x800, b"", False)
    with pytest.raises(InvalidInputError):
        CanFrame(1, bytes(9), False)


def test_encode_rounds_to_nearest_lsb() -> None:
    codec = Codec()
    # 12.3 / 0.1 is 122.99999999999999 in binary floating point; truncation would give 122
    frame = codec.encode("VESC_STATUS", {"erpm": 0, "current": 12.3, "duty": 0.0})
    assert struct.unpack(">ihh", frame.data)[1] == 123


def test_drive_command_frames() -> None:
    codec = Codec(controller_id=3)
    rpm, servo = encode_drive(codec, DriveCommand(1.5, 0.1), counter=257, t_ns=9)
    assert rpm.arbitration_id == (3 << 8) | 3 and struct.unpack(">i", rpm.data)[0] == round(4614 * 1.5)
    pos, ctr = struct.unpack(">HB", servo.data)
    assert ctr == 1 and pos == round((-1.2135 * 0.1 + 0.5304) * 1e4)
    brake, _ = encode_drive(codec, DriveCommand(0.0, 0.0, brake_current_a=10.0), counter=0, t_ns=0)
    assert brake.arbitration_id == (2 << 8) | 3 and struct.unpack(">i", brake.data)[0] == 10000
    estop = encode_estop(codec, engaged=True, source="host", reason="operator", counter=2, t_ns=0)
    assert estop.data == bytes([1, 0, 1, 2])
    with pytest.raises(InvalidInputError):
        encode_estop(codec, engaged=True, source="host", reason="bogus", counter=0, t_ns=0)


def test_frame_json_round_trip() -> None:
    frame = CanFrame(0x1B2A, b"\x01\x02", True, 123)
    assert CanFrame.from_json(frame.to_json()) == frame


def _signal_strategy(sig) -> st.SearchStrategy[float]:
    if sig.is_float:
        return st.floats(float(sig.minimum), float(sig.maximum), allow_nan=False, width=32)
    lo = math.ceil(float(sig.minimum) / float(sig.scale) - 1e-9)
    hi = math.floor(float(sig.maximum) / float(sig.scale) + 1e-9)
    return st.integers(lo, hi).map(lambda r, s=float(sig.scale): r * s)


_DB = load_database()


@pytest.mark.parametrize("name", [m.name for m in _DB.messages])
@settings(max_examples=60, deadline=None)
@given(data=st.data(), controller_id=st.integers(0, 255))
def test_round_trip_over_value_ranges(name: str, data: st.DataObject, controller_id: int) -> None:
    codec = Codec(controller_id=controller_id)
    msg = codec.message(name)
    values = {sig.name: data.draw(_signal_strategy(sig), label=sig.name) for sig in msg.signals}
    frame = codec.encode(name, values, t_ns=1)
    assert frame.dlc == msg.length
    dec = codec.decode(frame)
    assert dec.name == name
    for sig in msg.signals:
        tol = 1e-6 * max(1.0, abs(values[sig.name])) if sig.is_float else 0.5 * float(sig.scale) + 1e-12
        assert abs(dec[sig.name] - values[sig.name]) <= tol, sig.name


@settings(max_examples=200, deadline=None)
@given(
    ext=st.booleans(),
    ident=st.integers(0, (1 << 29) - 1),
    payload=st.binary(min_size=0, max_size=8),
)
def test_decode_never_returns_garbage(ext: bool, ident: int, payload: bytes) -> None:
    """Any frame either decodes to finite in-range values or is rejected; nothing else escapes."""
    if not ext:
        ident &= 0x7FF
    codec = Codec(controller_id=ident & 0xFF)
    try:
        dec = codec.decode(CanFrame(ident, payload, ext))
    except FrameRejected:
        return
    for sig in codec.message(dec.name).signals:
        v = dec[sig.name]
        assert np.isfinite(v)
        assert float(sig.minimum) - float(sig.scale) <= v <= float(sig.maximum) + float(sig.scale)
