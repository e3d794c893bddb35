"""Property tests of the harness's safety reactions under arbitrary bus traffic."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from resdob.core import ManualClock
from resdob.dynamics import F110Nominal
from resdob.firmware_bridge import HOST_TX, CanFrame, Codec, FrameRejected
from resdob.hil.harness import TELEMETRY, Harness, HarnessConfig, Method
from resdob.hil.task import CommutePolicy, CommuteTask
from resdob.sim import arena
from tests.hil.conftest import ScriptedBus

PERIOD = 10_000_000
STALE = 100_000_000


_CAR = Codec()


def _not_telemetry(frame: CanFrame) -> bool:
    """Junk that happens to decode as valid telemetry would make the scripted ages wrong."""
    try:
        return _CAR.decode(frame).name not in (*TELEMETRY, "ESTOP")
    except FrameRejected:
        return True


junk = st.builds(
    lambda ext, ident, data: CanFrame(ident & (0x1FFFFFFF if ext else 0x7FF), data, ext),
    st.booleans(),
    st.integers(0, (1 << 29) - 1),
    st.binary(max_size=8),
).filter(_not_telemetry)

period_plan = st.tuples(
    st.booleans(),  # telemetry this period?
    st.lists(junk, max_size=4),  # junk frames this period
    st.sampled_from([0.0, 0.0, 0.0, math.nan, 1e9]),  # yaw-rate fault
)

# runs of periods with and without telemetry, so that gaps around the 100 ms timeout are common
segment = st.tuples(
    st.integers(1, 15), st.integers(0, 20), st.lists(junk, max_size=3), st.sampled_from([0.0, math.nan])
)


def _expand(segments) -> list:
    plan = []
    for on, off, frames, yaw in segments:
        plan += [(True, frames if i == 0 else [], yaw if i == on - 1 else 0.0) for i in range(on)]
        plan += [(False, [], 0.0)] * off
    return plan


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    plan=st.one_of(
        st.lists(period_plan, min_size=5, max_size=60), st.lists(segment, min_size=1, max_size=6).map(_expand)
    )
)
def test_never_drives_on_stale_or_invalid_telemetry(plan) -> None:
    clock = ManualClock(0)
    bus = ScriptedBus(clock)
    task = CommuteTask()
    model = F110Nominal(steer_max=0.26)
    method = Method(policy=CommutePolicy(), model=model, specs=arena.SPECS, observation=task.observation)
    h = Harness(bus, method, clock, HarnessConfig(stale_timeout_ms=STALE / 1e6))
    car = Codec()
    host = Codec(accept=HOST_TX)
    last_good: dict[str, int] = {}
    estopped = False
    for k, (tel, frames, yaw) in enumerate(plan):
        t = k * PERIOD
        clock.set(t)
        if tel:
            ctr = k & 0xFF
            bus.inbox.append(car.encode("POSE", {"x": -1.5, "y": 0.0, "theta": 0.0, "counter": ctr}, t))
            bus.inbox.append(car.encode("TWIST", {"v_x": 0.5, "v_y": 0.0, "omega": 0.0, "counter": ctr}, t))
            bus.inbox.append(
                car.encode("IMU", {"yaw_rate": yaw, "accel_x": 0.0, "counter": ctr}, t, allow_invalid=True)
            )
            last_good["POSE"] = last_good["TWIST"] = t
            if math.isfinite(yaw) and abs(yaw) <= 50:
                last_good["IMU"] = t
        bus.inbox.extend(frames)
        n_before = len(bus.sent)
        out = h.step()
        sent = bus.sent[n_before:]
        decoded = []
        for f in sent:
            try:
                decoded.append(host.decode(f))
            except FrameRejected as err:
                raise AssertionError(f"harness sent an invalid frame: {err}") from err
        fresh = all(k2 in last_good and t - last_good[k2] <= STALE for k2 in TELEMETRY)
        rpm = [d for d in decoded if d.name == "VESC_SET_RPM" and d["erpm"] != 0]
        if rpm:
            assert fresh and not estopped, f"drove at step {k} on stale telemetry or during an e-stop"
            assert out.x is not None and np.all(np.isfinite(out.x))
        if not fresh and (t > STALE or all(k2 in last_good for k2 in TELEMETRY)):
            # stale: this very period must brake and e-stop
            names = [d.name for d in decoded]
            assert "VESC_SET_CURRENT_BRAKE" in names and "ESTOP" in names, (k, names)
            estopped = True
        if estopped:
            assert out.mode == "estop"
    # every frame that arrived went through validation: accepted or rejected, none lost or skipped
    delivered = sum(3 * int(p[0]) + len(p[1]) for p in plan)
    assert sum(h.stats.rejected.values()) + sum(h.stats.accepted.values()) == delivered
