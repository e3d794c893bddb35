"""The emulated car runs the bridge firmware's own C core against the real harness.

Both sides of each fault are checked: what the harness saw and what the firmware
counted. Everything runs lock-step on one ManualClock (no sleeps, no wall time).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from resdob.dynamics import F110Plant
from resdob.firmware_bridge import CAR_TX, CanFrame, Codec
from resdob.firmware_bridge.firmware import LIBRARY_ENV, BridgeFirmware, load_library
from resdob.hil.emulator import SERVO_PULSE_MIN_NS, CarEmulator, EmulatorConfig, FaultPlan
from resdob.hil.harness import HarnessConfig

PERIOD = 10_000_000
MS = 1_000_000
CAR = Codec(accept=CAR_TX)


def test_the_car_side_is_the_firmware(rig_factory) -> None:
    rig = rig_factory()
    rig.run(1.0)
    emu = rig.emulator
    assert isinstance(emu.firmware, BridgeFirmware)
    fw = emu.stats.firmware
    # every frame the harness sent reached the firmware and was accepted
    assert fw["rx_accepted"] == rig.host_bus.stats.tx == emu.stats.commands
    assert fw["servo_cmds"] == fw["host_heartbeats"] == fw["motor_cmds"] == 100
    assert fw["host_heartbeat_gaps"] == 0 and fw["rx_unknown_id"] == 0
    # the heartbeats the harness accepted are the ones the firmware made (t = 0, 20, ..., 1000 ms)
    assert fw["telemetry_sets"] == 51 == emu.stats.telemetry_sent
    assert rig.harness.stats.accepted["CAR_HEARTBEAT"] == 50  # the last set is still on the bus
    assert rig.harness.stats.accepted["POSE"] == 50 and rig.harness.stats.telemetry_gaps == 0
    # the plant steers by the firmware's servo pulse (1–2 ms for positions 0–1)
    assert emu.servo_position == pytest.approx((emu.firmware.servo_pulse_ns - SERVO_PULSE_MIN_NS) / 1e6)


def test_host_goes_silent_firmware_centres_the_servo_and_latches(rig_factory) -> None:
    """The watchdog scenario: the harness stops, the firmware's 300 ms watchdog trips."""
    rig = rig_factory()
    rig.emulator = emu = CarEmulator(rig.car_bus, F110Plant(), rig.clock, EmulatorConfig(watchdog_ms=300.0))
    sent: list[CanFrame] = []
    rig.car_bus.taps.append(lambda direction, frame: sent.append(frame) if direction == "tx" else None)
    rig.run(1.0)
    assert emu.mode == "driving" and not emu.estopped
    t_last = rig.clock.now_ns() - PERIOD  # the harness's last period
    steer_before = emu.servo_position
    latched_at = None
    for k in range(1, 60):  # only the car runs on; 10 ms advances of the shared clock
        rig.clock.set(t_last + PERIOD + k * PERIOD)
        emu.advance_to(rig.clock.now_ns())
        if emu.estopped and latched_at is None:
            latched_at = rig.clock.now_ns()
        if latched_at is None:
            assert emu.servo_position == steer_before  # the last command is held until the timeout
    assert latched_at is not None
    fw = emu.firmware
    # the firmware ticks at every physics step (2 ms): latched within watchdog + one step
    watchdog = 300 * MS
    first_latched_tick = t_last + watchdog + emu.config.physics_dt_ms * MS
    assert latched_at - PERIOD < first_latched_tick <= latched_at
    assert fw.estop_reason == "command_timeout" and emu.mode == "timeout"
    assert fw.servo_pulse_ns == SERVO_PULSE_MIN_NS + 530_400 and emu.servo_position == pytest.approx(0.5304)
    assert not fw.motor_enabled and emu.stats.firmware["watchdog_trips"] == 1
    # the firmware sent one ESTOP frame (car, command_timeout) when it latched, and the host side receives it
    (estop,) = [CAR.decode(f) for f in sent if f.arbitration_id == CAR.bus_id("ESTOP")]
    assert (estop["engaged"], estop["source"], estop["reason"]) == (1, 1, 6)
    assert first_latched_tick <= estop.t_ns <= latched_at
    received = []
    while (frame := rig.host_bus.recv(0.0)) is not None:
        received.append(frame.arbitration_id)
    assert CAR.bus_id("ESTOP") in received


def test_car_estop_button_goes_through_the_firmware(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(estop_at_s=1.0), config=HarnessConfig(latch_estop=False, recover_periods=5))
    outs = rig.run(1.5)
    trip = next(o for o in outs if o.mode == "estop")
    assert "estop:car_estop" in trip.events and 1.0e9 <= trip.t_ns <= 1.0e9 + PERIOD
    fw = rig.emulator.firmware
    assert fw.estopped and fw.estop_reason == "operator" and not fw.motor_enabled
    assert rig.emulator.stats.firmware["estop_latches"] == 1
    # the harness brakes with straight wheels; the firmware holds neutral whatever it is sent
    assert rig.emulator.servo_position == pytest.approx(0.5304)


def test_dropout_counters_keep_counting_on_the_car(rig_factory) -> None:
    """Frames lost on the wire leave a gap in the firmware's counters, which the harness counts."""
    rig = rig_factory(faults=FaultPlan(dropout_s=(1.0, 1.06)))
    outs = rig.run(1.5)
    assert all(o.mode == "driving" for o in outs)  # 60 ms < the 100 ms stale timeout
    assert rig.emulator.stats.faults_injected["dropout"] == 3
    assert rig.harness.stats.telemetry_gaps == 3  # one gap in each of POSE, TWIST and IMU


def test_faults_on_the_car_side_are_counted_by_the_firmware(rig_factory) -> None:
    """Junk the host side puts on the bus: the firmware rejects it and still obeys the commands."""
    rig = rig_factory()
    rig.run(0.2)
    host = Codec()
    t = rig.clock.now_ns()
    for k in range(5000):
        rig.host_bus.send(CanFrame(0x7F0, bytes([k & 0xFF]), False, t))
    rig.host_bus.send(CanFrame(host.bus_id("SERVO_CMD"), b"\x14\xb8", False, t))  # one byte short
    rig.host_bus.send(CanFrame(host.bus_id("POSE"), bytes(7), False, t))  # a car frame sent by a host
    rig.host_bus.send(CanFrame(host.bus_id("ESTOP"), bytes([1, 0, 9, 0]), False, t))  # reason 9: out of range
    outs = rig.run(0.3)
    fw = rig.emulator.stats.firmware
    assert fw["rx_unknown_id"] == 5001 and fw["rx_bad_dlc"] == 1 and fw["rx_out_of_range"] == 1
    assert not rig.emulator.estopped  # the invalid ESTOP was never acted upon
    assert all(o.mode == "driving" for o in outs) and fw["servo_cmds"] == 50
    assert rig.emulator.stats.rejected == 5003


def test_flood_and_protocol_faults_from_the_car(rig_factory) -> None:
    rig = rig_factory(
        faults=FaultPlan(wrong_dlc_s=(0.5, 0.56), unknown_id_s=(0.6, 0.7), flood_at_s=0.8, flood_frames=3000),
        config=HarnessConfig(max_frames_per_cycle=1024),
    )
    rig.run(1.5)
    st = rig.harness.stats
    assert st.rejected["bad_dlc"] == 3 and st.rejected["unknown_id"] == 5 + 3000
    fw = rig.emulator.stats.firmware
    assert fw["rx_accepted"] == rig.host_bus.stats.tx and fw["rx_unknown_id"] == 0


def test_missing_library_is_one_clear_cli_error(monkeypatch, tmp_path, capsys) -> None:
    from resdob.app.cli import main

    monkeypatch.setenv(LIBRARY_ENV, str(tmp_path / "libresdob_bridge.so"))
    load_library.cache_clear()
    try:
        code = main(["hil", "run", "--interface", "virtual", "--emulate", "--duration", "0.1"])
    finally:
        monkeypatch.delenv(LIBRARY_ENV)
        load_library.cache_clear()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert LIBRARY_ENV in err[0] and "make firmware" in err[0]


@pytest.mark.parametrize("name", ["faults_dob_cbf", "dropout_res_dob_cbf"])
def test_ci_logs_hold_what_the_firmware_sends(name: str, tmp_path) -> None:
    """Rerun the start of a CI log's session: the car's frames the harness received are byte-identical.

    Fails when the firmware (or the emulator around it) changes what goes on the
    bus without ci/generate_logs.sh being rerun.
    """
    from resdob.core import config_from_dict
    from resdob.hil.harness import HarnessConfig
    from resdob.hil.log import read_log
    from resdob.hil.methods import WorldConfig, method_config_from_dict
    from resdob.hil.session import SessionSpec, run_session

    log = read_log(Path(__file__).parents[2] / "ci" / "logs" / f"{name}.mcap")
    seconds = 7.0  # through the first faults of both logs (wrong DLC at 2 s, dropout at 6 s)
    harness = config_from_dict(HarnessConfig, log.meta("harness_config"))
    spec = SessionSpec(
        method=method_config_from_dict(log.meta("method_config"), harness.period_ns),
        harness=harness,
        emulator=config_from_dict(EmulatorConfig, log.meta("emulator_config")),
        world=config_from_dict(WorldConfig, log.meta("world_config")),
        faults=config_from_dict(FaultPlan, log.meta("faults")),
        duration_s=seconds,
    )
    rerun = tmp_path / "rerun.mcap"
    run_session(spec, rerun)

    def rx(data) -> list[tuple[int, int, str]]:
        out = [(m.data["t_ns"], m.data["id"], m.data["data"]) for m in data.messages("/can/rx")]
        return [r for r in out if r[0] < seconds * 1e9]

    logged, now = rx(log), rx(read_log(rerun))
    assert len(logged) > 1000
    assert now == logged
