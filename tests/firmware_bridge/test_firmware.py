"""The bridge firmware's C core, through its host library, checked against the DBC (cantools).

The host-side :class:`Codec` is the oracle: every frame the firmware sends must
decode to the values it was given (rounded and saturated the codec's way), and the
firmware must accept and reject received frames exactly as the codec does.
Time is injected: every call takes the nanosecond it happens at.
"""

from __future__ import annotations

import itertools
import math
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.core import InvalidInputError
from resdob.firmware_bridge import (
    CAR_TX,
    HOST_TX,
    CanFrame,
    Codec,
    FrameRejected,
    cheader,
    encode_estop,
    steering_to_servo,
)
from resdob.firmware_bridge.firmware import (
    FIRMWARE_DIR,
    LIBRARY_ENV,
    BridgeConfig,
    BridgeFirmware,
    FirmwareUnavailable,
    crc8,
    load_library,
    position_raw_to_pulse_ns,
    steering_to_pulse_ns,
)

MS = 1_000_000
HOST = Codec(accept=HOST_TX)
CAR = Codec(accept=CAR_TX)
NEUTRAL_NS = 1_000_000 + 100 * 5304


def servo_frame(position: float, t_ns: int, counter: int = 0) -> CanFrame:
    return HOST.encode("SERVO_CMD", {"position": position, "counter": counter}, t_ns)


def test_generated_header_matches_the_dbc() -> None:
    header = FIRMWARE_DIR / "core" / "resdob_dbc.h"
    assert header.read_text(encoding="utf-8") == cheader.render(), (
        "regenerate: python -m resdob.firmware_bridge.cheader firmware_bridge/firmware/core/resdob_dbc.h"
    )
    assert cheader.main(["--check", str(header)]) == 0


def test_header_check_fails_on_a_stale_copy(tmp_path: Path) -> None:
    stale = tmp_path / "resdob_dbc.h"
    stale.write_text(cheader.render().replace("0x212u", "0x213u"), encoding="utf-8")
    assert cheader.main(["--check", str(stale)]) == 1


def test_raw_ranges_are_the_codecs() -> None:
    sig = HOST.message("VESC_SET_CURRENT_BRAKE").get_signal_by_name("current")
    lo, hi = cheader.raw_range(sig)
    assert (lo, hi) == (0, 200_000)
    for raw, ok in ((lo, True), (hi, True), (hi + 1, False)):
        frame = CanFrame(HOST.bus_id("VESC_SET_CURRENT_BRAKE"), struct.pack(">i", raw), True)
        try:
            HOST.decode(frame)
            accepted = True
        except FrameRejected:
            accepted = False
        assert accepted is ok


# --- servo -------------------------------------------------------------------------------


@given(st.floats(-1.0, 1.0))
def test_steering_mapping_is_the_f1tenth_one(steer: float) -> None:
    pos = steering_to_servo(steer)
    assert steering_to_pulse_ns(steer) == 1_000_000 + 100 * round(pos / 1e-4)


def test_position_clamps_to_the_servo_limits() -> None:
    assert position_raw_to_pulse_ns(0) == 1_150_000
    assert position_raw_to_pulse_ns(10_000) == 1_850_000
    assert steering_to_pulse_ns(0.0) == NEUTRAL_NS
    assert steering_to_pulse_ns(math.nan) == NEUTRAL_NS


@given(st.floats(0.0, 1.0))
def test_servo_cmd_becomes_the_pulse(position: float) -> None:
    fw = BridgeFirmware()
    assert fw.receive(servo_frame(position, MS)) is None
    raw = round(position / 1e-4)
    assert fw.servo_pulse_ns == 1_000_000 + 100 * min(8500, max(1500, raw))


# --- receive: the same verdicts as the codec ---------------------------------------------


def _codec_verdict(frame: CanFrame) -> str | None:
    try:
        HOST.decode(frame)
    except FrameRejected as err:
        return err.reason
    return None


HOST_IDS = [(HOST.bus_id(n), HOST.message(n).is_extended_frame) for n in HOST_TX]


@settings(max_examples=400)
@given(
    st.one_of(
        st.sampled_from(HOST_IDS),
        st.tuples(st.integers(0, 0x7FF), st.just(False)),
        st.tuples(st.integers(0, 0x1FFFFFFF), st.just(True)),
        st.sampled_from([(CAR.bus_id(n), CAR.message(n).is_extended_frame) for n in CAR_TX]),
    ),
    st.binary(min_size=0, max_size=8),
    st.booleans(),
)
def test_receive_verdicts_match_the_codec(ident: tuple[int, bool], data: bytes, remote: bool) -> None:
    frame = CanFrame(ident[0], data, ident[1], MS, is_remote_frame=remote and len(data) == 0)
    assert BridgeFirmware().receive(frame) == _codec_verdict(frame)


@settings(max_examples=200)
@given(st.sampled_from(HOST_TX), st.data())
def test_valid_host_frames_of_every_message_are_accepted(name: str, data: st.DataObject) -> None:
    msg = HOST.message(name)
    values = {}
    for sig in msg.signals:
        lo, hi = float(sig.minimum), float(sig.maximum)
        values[sig.name] = data.draw(
            st.integers(int(lo), int(hi)) if sig.scale == 1 else st.floats(lo, hi), label=sig.name
        )
    frame = HOST.encode(name, values, MS)
    assert BridgeFirmware().receive(frame) is None


def test_another_vescs_motor_commands_are_unknown() -> None:
    fw = BridgeFirmware(BridgeConfig(controller_id=3))
    other = Codec(controller_id=4).encode("VESC_SET_RPM", {"erpm": 1000}, MS)
    ours = Codec(controller_id=3).encode("VESC_SET_RPM", {"erpm": 1000}, MS)
    assert fw.receive(other) == "unknown_id"
    assert fw.receive(ours) is None
    assert fw.mode(MS) == "driving"


# --- telemetry: bytes the codec decodes to the values given ------------------------------

coord = st.floats(-40.0, 40.0)
angle = st.floats(-20.0, 20.0)


def _expected(name: str, signal: str, v: float) -> float:
    sig = CAR.message(name).get_signal_by_name(signal)
    lo, hi = cheader.raw_range(sig)
    return min(hi, max(lo, round(v / float(sig.scale)))) * float(sig.scale)


@settings(max_examples=300)
@given(coord, coord, angle, coord, coord, coord, st.floats(-100.0, 100.0, width=32), st.floats(-500.0, 500.0))
def test_telemetry_frames_decode_to_the_samples(
    x: float, y: float, th: float, vx: float, vy: float, om: float, yaw: float, ax: float
) -> None:
    fw = BridgeFirmware()
    fw.set_pose(0, x, y, th)
    fw.set_twist(0, vx, vy, om)
    fw.set_imu(0, yaw, ax)
    fw.tick(0)
    frames = fw.transmit(0)
    dec = {d.name: d for d in map(CAR.decode, frames)}
    assert [d for d in dec] == ["CAR_HEARTBEAT", "IMU", "POSE", "TWIST"]
    assert dec["CAR_HEARTBEAT"]["mode"] == 0 and dec["CAR_HEARTBEAT"]["counter"] == 0
    wrapped = math.atan2(math.sin(th), math.cos(th))
    assert dec["POSE"]["x"] == _expected("POSE", "x", x)
    assert dec["POSE"]["y"] == _expected("POSE", "y", y)
    assert dec["POSE"]["theta"] == pytest.approx(_expected("POSE", "theta", wrapped), abs=1.01e-4)
    for sig, v in (("v_x", vx), ("v_y", vy), ("omega", om)):
        assert dec["TWIST"][sig] == _expected("TWIST", sig, v)
    assert dec["IMU"]["yaw_rate"] == struct.unpack(">f", struct.pack(">f", min(50.0, max(-50.0, yaw))))[0]
    assert dec["IMU"]["accel_x"] == _expected("IMU", "accel_x", ax)


@given(coord, coord, st.floats(-math.pi, math.pi), coord)
def test_in_range_telemetry_is_byte_identical_to_the_codec(x: float, y: float, th: float, v: float) -> None:
    fw = BridgeFirmware()
    fw.set_pose(0, x / 2, y / 2, th)
    fw.set_twist(0, v / 2, 0.0, 0.0)
    fw.set_imu(0, 0.25, 0.0)
    fw.tick(0)
    by_id = {f.arbitration_id: f.data for f in fw.transmit(0)}
    pose = CAR.encode("POSE", {"x": x / 2, "y": y / 2, "theta": th, "counter": 0})
    twist = CAR.encode("TWIST", {"v_x": v / 2, "v_y": 0.0, "omega": 0.0, "counter": 0})
    assert by_id[pose.arbitration_id] == pose.data
    assert by_id[twist.arbitration_id] == twist.data


@pytest.mark.parametrize("v", [0.0005, 0.0015, -0.0015, 0.0025, -0.0025, 1.0005, -2.5e-3, 32.767])
def test_ties_round_to_even_like_the_codec(v: float) -> None:
    fw = BridgeFirmware()
    fw.set_twist(0, v, -v, v)
    fw.tick(0)
    twist = next(f for f in fw.transmit(0) if f.arbitration_id == CAR.bus_id("TWIST"))
    assert twist.data == CAR.encode("TWIST", {"v_x": v, "v_y": -v, "omega": v, "counter": 0}).data


def test_a_faulty_imu_is_sent_as_nan_for_the_host_to_reject() -> None:
    fw = BridgeFirmware()
    for yaw, ax in ((math.nan, 0.0), (0.1, math.nan), (math.inf, 0.0)):
        fw.set_imu(0, yaw, ax)
        fw.tick(fw.next_telemetry_ns)
        imu = next(f for f in fw.transmit(0) if f.arbitration_id == CAR.bus_id("IMU"))
        with pytest.raises(FrameRejected) as err:
            CAR.decode(imu)
        assert err.value.reason == "non_finite"


def test_telemetry_runs_at_50_hz_with_counters_that_wrap() -> None:
    fw = BridgeFirmware()
    sent: list[tuple[int, int]] = []
    for t in range(0, 6_000 * MS, MS):  # a 1 kHz main loop for 6 s
        fw.set_pose(t, 0.0, 0.0, 0.0)
        fw.set_twist(t, 0.0, 0.0, 0.0)
        fw.set_imu(t, 0.0, 0.0)
        fw.tick(t)
        for f in fw.transmit(t):
            d = CAR.decode(f)
            sent.append((t, int(d["counter"])))
    times = sorted({t for t, _ in sent})
    assert len(times) == 300 and all(b - a == 20 * MS for a, b in itertools.pairwise(times))
    assert len(sent) == 4 * 300
    hb = [c for t, c in sent[::4]]
    assert hb == [k & 0xFF for k in range(300)]


def test_stale_sensors_are_not_sent() -> None:
    fw = BridgeFirmware(BridgeConfig(sensor_timeout_ms=50.0))
    fw.set_pose(0, 1.0, 2.0, 0.0)
    fw.set_twist(0, 0.0, 0.0, 0.0)
    fw.set_imu(0, 0.0, 0.0)
    fw.tick(0)
    assert len(fw.transmit(0)) == 4
    fw.tick(60 * MS)  # the localisation went silent: only the heartbeat goes out
    assert [CAR.decode(f).name for f in fw.transmit(0)] == ["CAR_HEARTBEAT"]
    assert fw.stats()["sensor_stale"] == 3


# --- watchdog and e-stop -----------------------------------------------------------------


def test_watchdog_centres_the_servo_and_latches_within_its_timeout() -> None:
    """The host stops sending: 1 ms main-loop ticks on an injected clock, no sleeps."""
    cfg = BridgeConfig(watchdog_ms=250.0)
    fw = BridgeFirmware(cfg)
    t_last = 40 * MS
    for t in range(0, t_last + 1, 10 * MS):  # the host at 100 Hz, steering hard left
        fw.receive(servo_frame(0.2, t, t // (10 * MS)))
        fw.tick(t)
    fw.transmit(t_last)
    assert fw.servo_pulse_ns == 1_200_000 and not fw.estopped
    latched_at = None
    estop_frames = []
    t = t_last
    while latched_at is None:
        t += MS
        fw.tick(t)
        estop_frames += [f for f in fw.transmit(t) if f.arbitration_id == CAR.bus_id("ESTOP")]
        if fw.estopped:
            latched_at = t
        else:
            assert fw.servo_pulse_ns == 1_200_000  # held until the timeout
    watchdog = round(cfg.watchdog_ms * MS)
    assert t_last + watchdog < latched_at <= t_last + watchdog + MS
    assert fw.servo_pulse_ns == NEUTRAL_NS and not fw.motor_enabled
    assert fw.estop_reason == "command_timeout" and fw.mode(latched_at) == "timeout"
    (frame,) = estop_frames
    d = CAR.decode(frame)
    assert (d["engaged"], d["source"], d["reason"]) == (1, 1, 6)  # car, command_timeout
    # latched: commands do not move the servo until the host clears the e-stop
    fw.receive(servo_frame(0.2, t + MS))
    assert fw.servo_pulse_ns == NEUTRAL_NS
    clear = encode_estop(HOST, engaged=False, source="host", reason="none", counter=0, t_ns=t + 2 * MS)
    assert fw.receive(clear) is None and not fw.estopped
    assert fw.servo_pulse_ns == NEUTRAL_NS  # neutral until the next command
    fw.receive(servo_frame(0.2, t + 3 * MS))
    assert fw.servo_pulse_ns == 1_200_000 and fw.stats()["watchdog_trips"] == 1


def test_no_command_ever_means_no_watchdog_trip() -> None:
    fw = BridgeFirmware()
    for t in range(0, 5_000 * MS, 50 * MS):
        fw.tick(t)
    assert not fw.estopped and fw.mode(5_000 * MS) == "idle"


def test_estop_clear_rules() -> None:
    fw = BridgeFirmware()
    fw.receive(servo_frame(0.3, 0))
    engage = encode_estop(HOST, engaged=True, source="host", reason="stale_telemetry", counter=0, t_ns=MS)
    fw.receive(engage)
    assert fw.estopped and fw.mode(MS) == "estop" and fw.servo_pulse_ns == NEUTRAL_NS
    fw.receive(encode_estop(HOST, engaged=False, source="remote", reason="none", counter=0, t_ns=2 * MS))
    assert fw.estopped  # only the host clears
    fw.receive(encode_estop(HOST, engaged=False, source="host", reason="none", counter=0, t_ns=3 * MS))
    assert not fw.estopped
    fw.set_estop_button(4 * MS, True)
    (frame,) = fw.transmit(4 * MS)
    assert CAR.decode(frame)["reason"] == 1 and fw.estop_reason == "operator"
    fw.receive(encode_estop(HOST, engaged=False, source="host", reason="none", counter=0, t_ns=5 * MS))
    assert fw.estopped  # the button is held
    fw.set_estop_button(6 * MS, False)
    fw.receive(encode_estop(HOST, engaged=False, source="host", reason="none", counter=0, t_ns=7 * MS))
    assert not fw.estopped
    st_ = fw.stats()
    assert st_["estop_latches"] == 2 and st_["estop_clears"] == 2 and st_["estop_clears_refused"] == 2


def test_flood_of_junk_does_not_hide_the_commands() -> None:
    fw = BridgeFirmware()
    for k in range(5000):
        assert fw.receive(CanFrame(0x7F0, bytes([k & 0xFF]), False, k)) == "unknown_id"
        if k % 1000 == 999:
            assert fw.receive(servo_frame(0.5, k)) is None
    s = fw.stats()
    assert s["rx_unknown_id"] == 5000 and s["servo_cmds"] == 5 and fw.servo_pulse_ns == 1_500_000


def test_localisation_link_over_uart() -> None:
    fw = BridgeFirmware()
    payload = struct.pack("<3f", 1.5, -0.25, 0.5)
    body = bytes([1, len(payload)]) + payload
    good = b"\xa5\x5a" + body + bytes([crc8(body)])
    fw.uart(0, b"\x00\xa5\x13" + good + good[:-1] + bytes([good[-1] ^ 0xFF]))
    s = fw.stats()
    assert s["uart_frames"] == 1 and s["uart_errors"] == 1
    fw.tick(MS)
    pose = next(CAR.decode(f) for f in fw.transmit(MS) if f.arbitration_id == CAR.bus_id("POSE"))
    assert (pose["x"], pose["y"], pose["theta"]) == (1.5, -0.25, 0.5)


# --- configuration and loading -----------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs",
    [{"telemetry_hz": 0.5}, {"watchdog_ms": 0.0}, {"watchdog_ms": 20_000.0}, {"controller_id": 256}],
)
def test_bad_config_is_refused(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        BridgeConfig(**kwargs)


def test_the_c_core_refuses_a_bad_config_and_stays_latched() -> None:
    lib = load_library()
    fw = BridgeFirmware()
    bad = BridgeConfig().to_c()
    bad.telemetry_period_ns = 0
    assert lib.bridge_init(fw._b, bad, 0) == -1
    assert fw.estopped and not fw.motor_enabled and fw.servo_pulse_ns == NEUTRAL_NS
    fw.tick(0)
    assert fw.transmit(0) == []


def test_missing_library_named_in_the_environment_is_a_clear_error(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.setenv(LIBRARY_ENV, str(tmp_path / "nope.so"))
    load_library.cache_clear()
    try:
        with pytest.raises(FirmwareUnavailable, match=r"nope\.so: no such file"):
            BridgeFirmware()
    finally:
        monkeypatch.delenv(LIBRARY_ENV)
        load_library.cache_clear()


def _copy_firmware(tmp_path: Path) -> Path:
    import shutil

    dst = tmp_path / "firmware"
    shutil.copytree(FIRMWARE_DIR / "core", dst / "core")
    shutil.copy(FIRMWARE_DIR / "Makefile", dst / "Makefile")
    return dst


def test_library_is_built_on_first_use(monkeypatch, tmp_path: Path) -> None:
    from resdob.firmware_bridge import firmware

    fresh = _copy_firmware(tmp_path)
    monkeypatch.setattr(firmware, "FIRMWARE_DIR", fresh)
    monkeypatch.delenv(LIBRARY_ENV, raising=False)
    load_library.cache_clear()
    try:
        assert not firmware.library_path().exists()
        BridgeFirmware()
        assert firmware.library_path() == fresh / "build" / "host" / "libresdob_bridge.so"
        assert firmware.library_path().is_file() and not firmware._stale(firmware.library_path())
    finally:
        load_library.cache_clear()


def test_without_a_compiler_the_error_says_what_to_do(monkeypatch, tmp_path: Path) -> None:
    from resdob.firmware_bridge import firmware

    monkeypatch.setattr(firmware, "FIRMWARE_DIR", _copy_firmware(tmp_path))
    monkeypatch.delenv(LIBRARY_ENV, raising=False)
    monkeypatch.setenv("CC", "no-such-cc")
    load_library.cache_clear()
    try:
        with pytest.raises(FirmwareUnavailable, match="make firmware"):
            BridgeFirmware()
    finally:
        load_library.cache_clear()
