"""Faults an unlucky field engineer (or an attacker) would hit: each gets the handled, fail-safe reaction."""

from __future__ import annotations

import gc

import numpy as np
import pytest

from resdob.core import ManualClock
from resdob.dynamics import F110Nominal
from resdob.firmware_bridge import ESTOP_REASONS, HOST_TX, CanFrame, Codec
from resdob.hil.emulator import FaultPlan
from resdob.hil.harness import Harness, HarnessConfig, Method, NotArmedError
from resdob.hil.task import CommutePolicy, CommuteTask
from resdob.sim import arena
from tests.hil.conftest import ScriptedBus, SilentBus, TimedScriptedBus

PERIOD = 10_000_000
CAR = Codec()
HOST = Codec(accept=HOST_TX)


def _decoded(out) -> list:
    return [HOST.decode(f) for f in out.sent]


def _names(out) -> list[str]:
    return [d.name for d in _decoded(out)]


def _telemetry(bus: ScriptedBus, t: int, ctr: int, x: float = -1.5, y: float = 0.0) -> None:
    bus.inbox.append(CAR.encode("POSE", {"x": x, "y": y, "theta": 0.0, "counter": ctr}, t))
    bus.inbox.append(CAR.encode("TWIST", {"v_x": 0.5, "v_y": 0.0, "omega": 0.0, "counter": ctr}, t))
    bus.inbox.append(CAR.encode("IMU", {"yaw_rate": 0.0, "accel_x": 0.0, "counter": ctr}, t))


def _scripted_harness(bus_cls=ScriptedBus, config: HarnessConfig | None = None):
    clock = ManualClock(0)
    bus = bus_cls(clock)
    task = CommuteTask()
    method = Method(
        policy=CommutePolicy(), model=F110Nominal(steer_max=0.26), specs=arena.SPECS, observation=task.observation
    )
    return clock, bus, Harness(bus, method, clock, config or HarnessConfig())


def test_a_pose_jump_beyond_what_the_car_can_do_estops_and_is_never_used() -> None:
    clock, bus, h = _scripted_harness()
    for k in range(10):
        clock.set(k * PERIOD)
        _telemetry(bus, k * PERIOD, k)
        assert h.step().mode == "driving"
    clock.set(10 * PERIOD)
    _telemetry(bus, 10 * PERIOD, 10, x=0.5)  # 2 m in 10 ms: a spoofed or broken localisation
    out = h.step()
    assert out.mode == "estop" and "estop:pose_jump" in out.events and out.x is None
    estop = next(d for d in _decoded(out) if d.name == "ESTOP")
    assert estop["engaged"] == 1 and estop["reason"] == ESTOP_REASONS["invalid_frame"]
    assert h.telemetry.latest["POSE"]["x"] == pytest.approx(-1.5)  # the jumped pose was not taken
    assert h.stats.rejected["pose_jump"] == 1 and h.stats.estop_reason == "pose_jump"
    # a jump e-stop latches even when stale-telemetry e-stops may recover
    for k in range(11, 80):
        clock.set(k * PERIOD)
        _telemetry(bus, k * PERIOD, k)
        assert h.step().mode == "estop"


def test_a_move_the_car_can_make_is_not_a_jump() -> None:
    clock, bus, h = _scripted_harness()
    for k in range(20):
        clock.set(k * PERIOD)
        _telemetry(bus, k * PERIOD, k, x=-1.5 + 0.05 * k)  # 5 m/s, under the 6 m/s limit
        assert h.step().mode == "driving"


def test_reordered_telemetry_never_overwrites_a_newer_frame() -> None:
    clock, bus, h = _scripted_harness(TimedScriptedBus)
    clock.set(0)
    _telemetry(bus, 0, 7)
    h.step()
    clock.set(PERIOD)
    _telemetry(bus, PERIOD, 8, x=-1.49)
    # a frame that was sent earlier (older bus time) but arrives later, and a repeated counter
    bus.inbox.append(CAR.encode("POSE", {"x": -1.6, "y": 0.0, "theta": 0.0, "counter": 7}, PERIOD // 2))
    bus.inbox.append(CAR.encode("POSE", {"x": -1.7, "y": 0.0, "theta": 0.0, "counter": 8}, PERIOD))
    out = h.step()
    assert out.mode == "driving" and out.x is not None and out.x[0] == pytest.approx(-1.49)
    assert h.stats.rejected["out_of_order"] == 2 and "rejected:out_of_order" in out.events


def test_telemetry_from_before_the_first_period_is_waited_out_not_driven_on_nor_an_estop() -> None:
    """A start-up pause (imports, a full garbage collection) leaves only old frames for the first
    step: the harness waits for fresh telemetry instead of latching a stale e-stop or driving."""
    clock, bus, h = _scripted_harness(TimedScriptedBus)
    _telemetry(bus, 0, 0)  # the car was up while the host started
    start = 300_000_000  # the loop's first period, 300 ms later (> the 100 ms stale timeout)
    clock.set(start)
    out = h.step()
    assert out.mode == "waiting" and out.x is None and not h.estopped
    clock.set(start + PERIOD)
    _telemetry(bus, start + PERIOD, 1)
    assert h.step().mode == "driving"
    # and with no fresh telemetry at all, the stale timeout from the start still e-stops
    clock, bus, h = _scripted_harness(TimedScriptedBus)
    _telemetry(bus, 0, 0)
    modes = []
    for k in range(15):
        clock.set(start + k * PERIOD)
        modes.append(h.step().mode)
    assert modes[0] == "waiting" and modes[-1] == "estop" and h.stats.estop_reason == "stale_telemetry"


def test_an_infeasible_step_brakes_and_is_reported(rig_factory) -> None:
    rig = rig_factory()
    rig.flt.infeasible_at = {50, 51}
    outs = rig.run(1.0)
    for k in (50, 51):
        assert outs[k].mode == "braking" and "uncertified" in outs[k].events
        names = _names(outs[k])
        assert names[0] == "VESC_SET_CURRENT_BRAKE" and "VESC_SET_RPM" not in names
    assert outs[52].mode == "driving"  # not latched: the next certified action drives again
    assert rig.harness.stats.uncertified == 2 and rig.harness.stats.infeasible == 2
    # the emulated car never saw the uncertified box-edge command
    assert rig.emulator.stats.brake_frames == 2


def test_late_telemetry_is_judged_by_its_bus_time_and_never_recovers_while_late(rig_factory) -> None:
    rig = rig_factory(
        faults=FaultPlan(delay_s=(1.0, 3.0), delay_ms=150.0),
        config=HarnessConfig(latch_estop=False, recover_periods=20),
    )
    outs = rig.run(4.0)
    trip = next(o for o in outs if "estop:stale_telemetry" in o.events)
    assert trip.t_ns <= 0.98e9 + 100e6 + PERIOD
    # every frame of the window is 150 ms old by its bus time: no driving until it ends
    late = [o for o in outs if trip.t_ns <= o.t_ns < 3.0e9 + 150e6]
    assert late and all(o.mode == "estop" for o in late)
    assert any(o.mode == "driving" for o in outs if o.t_ns > 3.2e9)  # fresh again: recovered


def test_no_command_goes_out_on_telemetry_that_went_stale_while_computing(rig_factory) -> None:
    rig = rig_factory()
    rig.flt.slow_at = {50: (rig.clock, 150_000_000)}
    outs = rig.run(1.0)
    slow = outs[50]
    assert slow.mode == "estop" and "estop:stale_telemetry" in slow.events
    assert "VESC_SET_RPM" not in _names(slow) and _names(slow)[0] == "VESC_SET_CURRENT_BRAKE"


def test_more_missed_deadlines_than_the_budget_estop_with_reason_deadline(rig_factory) -> None:
    rig = rig_factory(config=HarnessConfig(deadline_budget=5))
    outs: list = []

    def after_step(out) -> None:
        outs.append(out)
        if rig.harness.stats.steps >= 20 and not rig.harness.estopped:
            rig.clock.advance(25_000_000)  # from step 20 every period overruns by 15 ms: one tick skipped each

    rig.run_realtime(0.5, after_step)
    trip = next(o for o in outs if "estop:deadline" in o.events)
    assert rig.harness.stats.estop_reason == "deadline"
    estop = next(d for d in _decoded(trip) if d.name == "ESTOP")
    assert estop["reason"] == ESTOP_REASONS["deadline"]
    assert all(o.mode == "estop" for o in outs[outs.index(trip) :])
    assert rig.harness.stats.deadline_missed == 6  # the 6th miss within 1 s trips the very next period


@pytest.mark.parametrize(
    "data", [b"\xff\x01\x01\x00", b"\x01", b"\x00\x01\x01\x00", b"\x01\x01\x01\x00"], ids=["0xff", "short", "0", "1"]
)
def test_any_frame_on_the_cars_estop_id_is_an_estop(rig_factory, data: bytes) -> None:
    rig = rig_factory()
    rig.run(0.2)
    rig.car_bus.send(CanFrame(CAR.bus_id("ESTOP"), data, False))
    outs = rig.run(0.05)
    assert outs[0].mode == "estop" and "estop:car_estop" in outs[0].events
    assert rig.harness.stats.estop_reason == "car_estop"


def test_an_out_of_range_id_from_the_driver_is_rejected_and_counted(rig_factory) -> None:
    import can

    rig = rig_factory()
    rig.run(0.2)
    raw = can.Bus(interface="virtual", channel=rig.host_bus.channel, preserve_timestamps=True)
    try:
        t = rig.clock.now_ns() / 1e9
        raw.send(can.Message(arbitration_id=0x900, is_extended_id=False, data=b"\x01", timestamp=t))
        outs = rig.run(0.05)
    finally:
        raw.shutdown()
    assert rig.harness.stats.rejected["bad_id"] == 1 and "rejected:bad_id" in outs[0].events
    assert all(o.mode == "driving" for o in outs)


def test_the_arm_check_is_fail_closed() -> None:
    method = Method(policy=CommutePolicy(), model=F110Nominal(), specs=())
    for vague in (1, "yes", None):  # truthy or unset is not a declaration
        with pytest.raises(NotArmedError):
            Harness(SilentBus(vague), method, ManualClock())


def test_the_realtime_loop_runs_without_automatic_gc_and_restores_it(rig_factory) -> None:
    rig = rig_factory()
    seen: list[tuple[bool, int]] = []
    assert gc.isenabled()
    report = rig.run_realtime(0.2, lambda out: seen.append((gc.isenabled(), gc.get_freeze_count())))
    assert seen and all(not enabled and frozen > 0 for enabled, frozen in seen)
    assert report.gc_collections == report.steps  # every period had idle time for a young collection
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert np.all(np.isfinite(rig.harness.stats.compute_ns))


def test_starting_inside_the_hazard_margin_brakes_instead_of_sending_the_uncertified_action(tmp_path) -> None:
    """The real RES-DOB-CBF filter, the car started inside the hazard: every drive command was certified."""
    from resdob.hil.emulator import EmulatorConfig
    from resdob.hil.log import read_log
    from resdob.hil.replay import check_log
    from resdob.hil.session import SessionSpec, run_session

    log = tmp_path / "inside.mcap"
    summary = run_session(SessionSpec(emulator=EmulatorConfig(x0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)), duration_s=1.0), log)
    assert summary["harness"]["uncertified"] > 0 and summary["modes"]["braking"] > 0
    data = read_log(log)
    infeasible = {m.data["step"] for m in data.messages("/hil/filtered_action") if not m.data["feasible"]}
    braking = {m.data["step"] for m in data.messages("/hil/timing") if m.data["mode"] == "braking"}
    assert infeasible and infeasible == braking
    rep = check_log(log)
    assert rep.checks["certified_only"] and rep.checks["records_complete"]
