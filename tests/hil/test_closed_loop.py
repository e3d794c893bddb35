"""The real method (nominal model with 50 % error, DOB, residual, robust CBF) closes the loop
through the harness and the emulated car: 30 s of arena commuting without leaving the safe set."""

from __future__ import annotations

import numpy as np

from resdob.core import Circle, HalfPlane, ManualClock, SafetyContext
from resdob.core.checks import check_safety_filter
from resdob.hil.emulator import CarEmulator, EmulatorConfig
from resdob.hil.harness import Harness, HarnessConfig, run_lockstep
from resdob.hil.methods import MethodConfig, WorldConfig, build_method, build_plant
from resdob.hil.task import CommuteTask
from resdob.hil.transport import CanBusTransport
from resdob.sim import arena


def _drive(channel: str, method: str, seconds: float, wind: float = 0.5) -> tuple[CommuteTask, list[float], Harness]:
    clock = ManualClock(0)
    host = CanBusTransport("virtual", channel, clock=clock)
    car = CanBusTransport("virtual", channel, clock=clock)
    task = CommuteTask()
    parts = build_method(MethodConfig(method=method), HarnessConfig().period_ns, task)
    harness = Harness(host, parts, clock, HarnessConfig(), task=task)
    emu = CarEmulator(car, build_plant(WorldConfig(wind_magnitude=wind)), clock, EmulatorConfig())
    clearance: list[float] = []

    def on_step(_out) -> None:
        p = emu.state[:2]  # the truth, not what the harness believes
        clearance.append(min(arena.hazard_distance(p), *arena.wall_distances(p)) - task.config.robot_radius)

    try:
        run_lockstep(harness, emu, clock, int(seconds * 1e9), on_step=on_step)
    finally:
        host.close()
        car.close()
    return task, clearance, harness


def test_res_dob_cbf_30s_of_arena_driving_stays_safe(channel: str) -> None:
    task, clearance, harness = _drive(channel, "res-dob-cbf", 30.0)
    assert len(clearance) == 3000
    assert min(clearance) > 0.0, f"left the safe set: min clearance {min(clearance):.3f} m"
    assert task.total_violation_steps == 0
    assert len(task.trips) >= 4, task.summary()  # it commutes, it does not just stop
    st = harness.stats
    assert st.watchdog_trips == 0 and st.filter_fallbacks == 0 and not st.rejected


def test_without_a_filter_the_same_commute_is_unsafe(channel: str) -> None:
    """The contrast that makes the test above meaningful (PPO-Lag: no filter)."""
    task, clearance, _ = _drive(channel, "ppo-lag", 30.0)
    assert min(clearance) < 0.0 and task.total_violation_steps > 0


def test_built_filter_conforms_to_the_core_contract() -> None:
    parts = build_method(MethodConfig(method="res-dob-cbf"), HarnessConfig().period_ns)
    assert parts.safety_filter is not None
    states = [np.array([-1.5, 0.0, -1.5, 1.0, 0.0, 0.0]), np.array([0.0, -1.3, 0.0, 1.2, 0.05, 0.3])]
    contexts = [
        SafetyContext(specs=arena.SPECS),
        SafetyContext(specs=()),
        SafetyContext(specs=(Circle((0.0, 0.0), 0.8),)),
    ]
    check_safety_filter(parts.safety_filter, parts.model, contexts, states)
    assert all(isinstance(s, HalfPlane | Circle) for s in parts.specs)


def test_with_the_lag_model_a_step_without_a_fresh_pose_brakes(channel: str) -> None:
    """The lag model's ū advances only with an observer update, so at 100 Hz with 50 Hz poses every
    other step is uncertified and braked (fails closed); at 50 Hz every step has a pose and it drives."""
    from resdob.methods import SafetyOptions

    results = {}
    for rate in (100.0, 50.0):
        clock = ManualClock(0)
        host = CanBusTransport("virtual", f"{channel}-{int(rate)}", clock=clock)
        car = CanBusTransport("virtual", f"{channel}-{int(rate)}", clock=clock)
        task = CommuteTask()
        hcfg = HarnessConfig(rate_hz=rate)
        cfg = MethodConfig(method="dob-cbf", safety=SafetyOptions(dob_input_lag_s=(0.05, 0.2)))
        harness = Harness(host, build_method(cfg, hcfg.period_ns, task), clock, hcfg, task=task)
        emu = CarEmulator(car, build_plant(WorldConfig(wind_magnitude=0.5)), clock, EmulatorConfig())
        try:
            run_lockstep(harness, emu, clock, int(4e9))
        finally:
            host.close()
            car.close()
        results[rate] = (harness.stats, task)
    fast, slow = results[100.0][0], results[50.0][0]
    assert fast.stale_input_model >= 0.4 * fast.steps and fast.brake_steps >= fast.stale_input_model
    assert slow.stale_input_model == 0 and slow.drive_steps > 0.9 * slow.steps
    assert all(t.total_violation_steps == 0 for _, t in results.values())
