"""Harness + emulator back to back on the virtual bus: the loop, the watchdogs, fault injection."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from resdob.core import InvalidInputError, ManualClock
from resdob.dynamics import F110Nominal
from resdob.firmware_bridge import CanFrame, Codec
from resdob.hil.emulator import FaultPlan
from resdob.hil.harness import Harness, HarnessConfig, Method, NotArmedError
from resdob.hil.task import CommutePolicy
from tests.hil.conftest import SilentBus

PERIOD = 10_000_000


def _names(out) -> list[str]:
    codec = Codec()
    return [_name(codec, f) for f in out.sent]


def _name(codec: Codec, frame: CanFrame) -> str:
    for name in codec.message_names:
        if codec.bus_id(name) == frame.arbitration_id and codec.message(name).is_extended_frame == frame.is_extended_id:
            return name
    return "?"


def test_refuses_a_real_bus_without_arm() -> None:
    model = F110Nominal()
    method = Method(policy=CommutePolicy(), model=model, specs=())
    with pytest.raises(NotArmedError, match="--arm"):
        Harness(SilentBus(False), method, ManualClock())
    Harness(SilentBus(False), method, ManualClock(), HarnessConfig(arm=True))  # armed: accepted


def test_config_validation() -> None:
    with pytest.raises(InvalidInputError):
        HarnessConfig(rate_hz=200)
    with pytest.raises(InvalidInputError):
        HarnessConfig(stale_timeout_ms=0)
    assert HarnessConfig(rate_hz=50).period_ns == 20_000_000


def test_loop_closes_and_drives_toward_the_goal(rig_factory) -> None:
    rig = rig_factory()
    outs = rig.run(6.0)
    assert len(outs) == 600
    assert outs[0].mode == "driving"  # the emulator's first telemetry arrives before the first period
    assert all(o.mode == "driving" for o in outs)
    assert rig.harness.stats.rejected == {}
    # telemetry is 50 Hz: 300 sets in 6 s
    assert rig.harness.stats.accepted["POSE"] == 300
    # the commute policy (no real filter here) went round the hazard to the east goal
    assert len(rig.task.trips) == 1 and 2.0 < rig.task.trips[0].duration_s < 6.0
    # what the harness believed matches the car within the pose quantisation
    np.testing.assert_allclose(outs[-1].x[:2], rig.emulator.state[:2], atol=0.1)
    # every period sent RPM + servo + heartbeat, and the emulator obeyed them
    assert _names(outs[10]) == ["VESC_SET_RPM", "SERVO_CMD", "HOST_HEARTBEAT"]
    assert rig.emulator.stats.rpm_frames == 600 and rig.emulator.mode == "driving"
    # the observer is fed each new measurement once (50 Hz), never a held one
    assert len(rig.observer.calls) == 299 and rig.observer.resets == 1
    assert len({c[0] for c in rig.observer.calls}) == 299


def test_telemetry_dropout_brakes_and_estops_within_one_period(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(dropout_s=(1.0, 1.5)))
    outs = rig.run(2.0)
    stale = rig.harness.config.stale_timeout_ns
    # last telemetry before the dropout was sent at 0.98 s
    t_last = 980_000_000
    trip = next(o for o in outs if o.mode == "estop")
    assert "estop:stale_telemetry" in trip.events
    assert t_last + stale < trip.t_ns <= t_last + stale + PERIOD
    assert _names(trip) == ["VESC_SET_CURRENT_BRAKE", "SERVO_CMD", "ESTOP", "HOST_HEARTBEAT"]
    assert all(o.mode == "driving" for o in outs if o.t_ns < t_last + stale)
    # latched: it keeps braking after telemetry comes back, and the car obeys the e-stop
    assert all(o.mode == "estop" for o in outs if o.t_ns >= trip.t_ns)
    assert rig.emulator.estopped and rig.emulator.stats.brake_frames > 0
    assert rig.harness.stats.estop_reason == "stale_telemetry"


def test_dropout_recovery_when_not_latched(rig_factory) -> None:
    rig = rig_factory(
        faults=FaultPlan(dropout_s=(1.0, 1.3)), config=HarnessConfig(latch_estop=False, recover_periods=20)
    )
    outs = rig.run(2.5)
    modes = [o.mode for o in outs]
    first_estop = modes.index("estop")
    assert "driving" in modes[first_estop:], "should resume after fresh telemetry"
    cleared = next(o for o in outs if "estop_cleared" in o.events)
    assert cleared.t_ns >= 1_300_000_000 + 19 * PERIOD
    assert not rig.emulator.estopped  # the clear frame released the car's latch
    assert rig.observer.resets == 2  # observer restarted after the gap, never fed stale state


def test_delayed_frames_within_and_beyond_the_timeout(rig_factory) -> None:
    small = rig_factory(faults=FaultPlan(delay_s=(1.0, 2.0), delay_ms=30.0))
    outs = small.run(2.0)
    assert all(o.mode == "driving" for o in outs)
    big = rig_factory(faults=FaultPlan(delay_s=(1.0, 2.0), delay_ms=150.0))
    outs = big.run(2.0)
    trip = next(o for o in outs if o.mode == "estop")
    assert "estop:stale_telemetry" in trip.events and trip.t_ns <= 0.98e9 + 100e6 + PERIOD


def test_wrong_dlc_is_rejected_and_never_used(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(wrong_dlc_s=(1.0, 1.06)))
    outs = rig.run(1.5)
    assert rig.harness.stats.rejected["bad_dlc"] == 3
    assert rig.emulator.stats.faults_injected["wrong_dlc"] == 3
    # POSE was held at its last good value for those periods, not decoded from short payloads
    assert rig.harness.stats.accepted["POSE"] == 75 - 3
    assert all(o.mode == "driving" for o in outs)  # 60 ms gap < 100 ms timeout: no trip


def test_unknown_ids_are_rejected_and_counted(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(unknown_id_s=(0.5, 1.0)))
    outs = rig.run(1.2)
    assert rig.harness.stats.rejected["unknown_id"] == 25
    assert all(o.mode == "driving" for o in outs)
    assert any(e == "rejected:unknown_id" for o in outs for e in o.events)


def test_flood_of_frames_is_survived_and_counted(rig_factory) -> None:
    rig = rig_factory(
        faults=FaultPlan(flood_at_s=1.0, flood_frames=6000), config=HarnessConfig(max_frames_per_cycle=1024)
    )
    outs = rig.run(2.0)
    st = rig.harness.stats
    # every junk frame is accounted for: handled (rejected) or dropped unread as an old backlog
    assert st.rejected["unknown_id"] + st.dropped_frames == 6000
    assert st.dropped_frames > 0 and st.flood_cycles >= 1
    assert any("dropped" in o.events for o in outs)
    # nothing unsafe is sent while the backlog drains
    for o in outs:
        if o.mode != "driving":
            assert _names(o)[0] == "VESC_SET_CURRENT_BRAKE"
    assert st.steps == 200


def test_nan_in_a_decoded_value_is_never_acted_upon(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(nan_yaw_s=(1.0, 1.5)))
    outs = rig.run(2.0)
    assert rig.harness.stats.rejected["non_finite"] == 25
    assert all(np.all(np.isfinite(x)) for x in rig.flt.seen)
    trip = next(o for o in outs if o.mode == "estop")  # IMU stale after 100 ms of NaN
    assert "estop:stale_telemetry" in trip.events
    assert trip.t_ns <= 0.98e9 + 100e6 + PERIOD


def test_estop_from_the_car_brakes_at_once(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(estop_at_s=1.0))
    outs = rig.run(1.5)
    trip = next(o for o in outs if o.mode == "estop")
    assert "estop:car_estop" in trip.events
    assert 1.0e9 <= trip.t_ns <= 1.0e9 + PERIOD
    assert rig.harness.stats.estop_reason == "car_estop"
    assert all(o.mode == "estop" for o in outs if o.t_ns >= trip.t_ns)


def test_component_failure_fails_safe(rig_factory) -> None:
    rig = rig_factory()
    rig.flt.explode_at = 50
    outs = rig.run(1.0)
    assert outs[50].mode == "estop" and "estop:fault" in outs[50].events
    assert _names(outs[50])[0] == "VESC_SET_CURRENT_BRAKE"
    assert rig.harness.stats.estop_reason == "fault"


def test_no_telemetry_at_all_trips_after_the_timeout(rig_factory) -> None:
    rig = rig_factory(faults=FaultPlan(dropout_s=(0.0, 10.0)))
    outs = rig.run(0.5)
    assert outs[0].mode == "waiting" and _names(outs[0])[0] == "VESC_SET_CURRENT_BRAKE"
    trip = next(o for o in outs if o.mode == "estop")
    assert 100e6 < trip.t_ns <= 100e6 + PERIOD


def test_command_timeout_cuts_the_motor_when_the_host_goes_silent(rig_factory) -> None:
    rig = rig_factory()
    rig.run(1.0)
    assert rig.emulator.mode == "driving"
    v_before = rig.emulator.state[3]
    # host dies: only the emulator keeps running
    t = rig.clock.now_ns()
    for k in range(1, 151):
        rig.clock.set(t + k * PERIOD)
        rig.emulator.advance_to(rig.clock.now_ns())
        if k == 99:
            assert rig.emulator.mode == "driving"
    assert rig.emulator.mode == "timeout" and rig.emulator.stats.timeouts == 1
    assert rig.emulator.state[3] < 0.3 * v_before


def test_frames_from_the_wrong_side_are_rejected(rig_factory) -> None:
    rig = rig_factory()
    rig.run(0.2)
    # a second host-side device sends SET_RPM: the harness must not treat it as telemetry
    codec = Codec()
    rig.car_bus.send(codec.encode("VESC_SET_RPM", {"erpm": 1000}, rig.clock.now_ns()))
    rig.car_bus.send(CanFrame(codec.bus_id("POSE"), struct.pack(">hhhB", 1, 2, 3, 4), True, rig.clock.now_ns()))
    rig.run(0.02)
    assert rig.harness.stats.rejected["unknown_id"] == 2
    assert math.isfinite(rig.harness.stats.to_dict()["latency_p50_us"])


def test_realtime_loop_counts_missed_deadlines(rig_factory) -> None:
    """run_realtime on a ManualClock whose 'sleep' advances it: deterministic, no wall time."""
    rig = rig_factory()
    slow_steps = {30, 31, 60}

    def after_step(out) -> None:
        if rig.harness.stats.steps in slow_steps:
            rig.clock.advance(25_000_000)  # this period computed for 25 ms: misses 2 ticks

    report = rig.run_realtime(1.0, after_step)
    # 25 ms overruns after steps 30, 31 and 60: the ticks that could not start within a
    # period are skipped and counted (1 + 2 + 1); the schedule itself never drifts
    assert report.deadline_missed == 4
    assert rig.harness.stats.deadline_missed == 4
    assert report.steps == 100 - 4
    late = sorted(j for j in report.period_jitter_ns if j > 0)
    assert late == [5_000_000, 5_000_000]  # the two ticks that started 5 ms late
