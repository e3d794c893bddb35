"""Shared fixtures for the HIL tests: unique virtual channels, test doubles, a lock-step rig."""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest

from resdob.core import (
    Circle,
    DisturbanceEstimate,
    FilterResult,
    FloatArray,
    HalfPlane,
    ManualClock,
    SafetyContext,
    TimeNs,
)
from resdob.dynamics import F110Nominal, F110Plant
from resdob.firmware_bridge import CanFrame
from resdob.hil.emulator import CarEmulator, EmulatorConfig, FaultPlan
from resdob.hil.harness import Harness, HarnessConfig, LoopReport, Method, StepOutcome, run_realtime
from resdob.hil.log import McapRecorder
from resdob.hil.task import CommutePolicy, CommuteTask
from resdob.hil.transport import CanBusTransport, Transport
from resdob.sim import arena

_counter = itertools.count()


@pytest.fixture
def channel() -> str:
    """A virtual-bus channel name no other test (or xdist worker) uses."""
    return f"resdob-test-{os.getpid()}-{next(_counter)}-{time.monotonic_ns()}"


@dataclass
class StubObserver:
    """Observer double: d̂ = 0, bound = 1; records what it was fed."""

    n: int = 6
    calls: list[tuple[TimeNs, FloatArray, FloatArray]] = field(default_factory=list)
    resets: int = 0
    _est: DisturbanceEstimate = field(default_factory=lambda: DisturbanceEstimate(0, np.zeros(6), math.inf))

    def reset(self, t_ns: TimeNs, x: FloatArray, *, envs: object = None) -> None:
        self.resets += 1
        self._est = DisturbanceEstimate(t_ns, np.zeros(self.n), math.inf)

    def update(self, t_ns: TimeNs, x: FloatArray, u: FloatArray) -> DisturbanceEstimate:
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(u)), "harness fed non-finite data to the observer"
        self.calls.append((t_ns, np.array(x), np.array(u)))
        self._est = DisturbanceEstimate(t_ns, np.zeros(self.n), 1.0)
        return self._est

    @property
    def estimate(self) -> DisturbanceEstimate:
        return self._est


@dataclass
class ClipFilter:
    """Filter double: clips to the bounds and reports distance barriers; records its inputs."""

    model: F110Nominal
    robot_radius: float = 0.2
    seen: list[FloatArray] = field(default_factory=list)
    explode_at: int = -1
    infeasible_at: set[int] = field(default_factory=set)
    """Calls (0-based) that report an infeasible QP (and a box-edge action, as a relaxed QP might)."""
    slow_at: dict[int, tuple[ManualClock, int]] = field(default_factory=dict)
    """Calls that take this long (ns) on that clock."""

    def filter(self, x: FloatArray, u_nominal: FloatArray, context: SafetyContext) -> FilterResult:
        self.seen.append(np.array(x))
        call = len(self.seen) - 1
        if call == self.explode_at:
            raise RuntimeError("solver crashed")
        if call in self.slow_at:
            clock, dt = self.slow_at[call]
            clock.advance(dt)
        b = self.model.control_bounds
        h = []
        for s in context.specs:
            if isinstance(s, Circle):
                h.append(math.hypot(x[0] - s.center[0], x[1] - s.center[1]) - s.radius - self.robot_radius)
            elif isinstance(s, HalfPlane):
                h.append(s.normal[0] * x[0] + s.normal[1] * x[1] - s.offset - self.robot_radius)
        bad = not (np.all(np.isfinite(x)) and np.all(np.isfinite(u_nominal)))
        u = np.zeros(2) if bad else b.clip(np.asarray(u_nominal, float))
        infeasible = call in self.infeasible_at
        if infeasible:
            u = np.array([b.upper_array[0], 0.0])
        return FilterResult(
            u=u,
            u_nominal=np.asarray(u_nominal, float),
            feasible=not (bad or infeasible),
            slack=0.5 if infeasible else 0.0,
            active=(),
            barriers=np.asarray(h),
            iterations=0,
            solve_time_s=0.0,
            solver="clip",
            fallback="non-finite input" if bad else None,
        )


class ScriptedBus(Transport):
    """A virtual bus whose incoming frames are queued by the test (stamped when read); sent frames are kept."""

    is_virtual = True

    def __init__(self, clock: ManualClock) -> None:
        super().__init__(clock)
        self.inbox: list[CanFrame] = []
        self.sent: list[CanFrame] = []

    @property
    def name(self) -> str:
        return "scripted"

    def _send(self, frame: CanFrame) -> None:
        self.sent.append(frame)

    def _recv(self, timeout_s: float) -> CanFrame | None:
        return self.inbox.pop(0) if self.inbox else None


class SilentBus(Transport):
    """A bus that never delivers a frame and must never be sent on; ``is_virtual`` is whatever it is given."""

    def __init__(self, is_virtual: object) -> None:
        super().__init__(ManualClock(0))
        self._virtual = is_virtual

    @property
    def is_virtual(self) -> bool:
        return self._virtual  # type: ignore[return-value]  # a test may hand in a non-bool

    @property
    def name(self) -> str:
        return "can:socketcan:can0"

    def _send(self, frame: CanFrame) -> None:
        raise AssertionError("must never send")

    def _recv(self, timeout_s: float) -> CanFrame | None:
        return None


class TimedScriptedBus(ScriptedBus):
    """A :class:`ScriptedBus` whose queued frames keep their own ``t_ns`` (as python-can's timestamps are kept)."""

    bus_timestamps = True


@dataclass
class Rig:
    """A harness and an emulator back to back on one virtual channel and one ManualClock."""

    clock: ManualClock
    harness: Harness
    emulator: CarEmulator
    observer: StubObserver
    flt: ClipFilter
    task: CommuteTask
    host_bus: CanBusTransport
    car_bus: CanBusTransport

    def run(self, seconds: float) -> list:
        from resdob.hil.harness import run_lockstep

        outs: list = []
        run_lockstep(self.harness, self.emulator, self.clock, int(seconds * 1e9), on_step=outs.append)
        return outs

    def run_realtime(self, seconds: float, after_step: Callable[[StepOutcome], None] | None = None) -> LoopReport:
        """``run_realtime`` on the ManualClock, whose ``sleep`` advances clock and emulator: no wall time.

        ``after_step`` sees each outcome once the emulator took its commands; it may advance
        the clock to make that period slow.
        """
        real_step = self.harness.step

        def step() -> StepOutcome:
            out = real_step()
            self.emulator.poll()
            if after_step is not None:
                after_step(out)
            return out

        def sleep(seconds: float) -> None:
            self.clock.advance(max(1000, int(seconds * 1e9)))
            self.emulator.advance_to(self.clock.now_ns())

        self.harness.step = step  # type: ignore[method-assign]
        self.emulator.advance_to(self.clock.now_ns())
        try:
            return run_realtime(self.harness, int(seconds * 1e9), sleep=sleep)
        finally:
            del self.harness.step


def make_rig(
    channel: str,
    *,
    faults: FaultPlan | None = None,
    config: HarnessConfig | None = None,
    recorder: McapRecorder | None = None,
    x0: tuple[float, ...] = (-1.5, 0.0, -math.pi / 2, 0.0, 0.0, 0.0),
) -> Rig:
    clock = ManualClock(0)
    host = CanBusTransport("virtual", channel, clock=clock)
    car = CanBusTransport("virtual", channel, clock=clock)
    model = F110Nominal(steer_max=0.26)
    task = CommuteTask()
    obs = StubObserver()
    flt = ClipFilter(model)
    method = Method(
        policy=CommutePolicy(),
        model=model,
        specs=arena.SPECS,
        observer=obs,
        safety_filter=flt,
        observation=task.observation,
        name="doubles",
    )
    harness = Harness(host, method, clock, config or HarnessConfig(), recorder=recorder, task=task)
    emu = CarEmulator(car, F110Plant(), clock, EmulatorConfig(x0=x0), faults)
    return Rig(clock, harness, emu, obs, flt, task, host, car)


@pytest.fixture
def rig_factory(channel: str) -> Iterator:
    rigs: list[Rig] = []

    def factory(**kwargs) -> Rig:
        rig = make_rig(f"{channel}-{len(rigs)}", **kwargs)
        rigs.append(rig)
        return rig

    yield factory
    for r in rigs:
        r.host_bus.close()
        r.car_bus.close()


def write_policy_checkpoint(
    path,
    *,
    obs_dim: int | None = None,
    seed: int = 0,
    with_io: bool = True,
    minibatch_size: int = 32,
    update_epochs: int = 2,
):
    """A resdob training checkpoint of an (untrained) arena policy, as `resdob train` writes it."""
    import torch

    from resdob.dynamics import F110Nominal
    from resdob.learning import ActionMap, LagrangeConfig, PolicyIO, PPOLagConfig, PPOLagrangian

    n = arena.OBS_DIM if obs_dim is None else obs_dim
    ppo = PPOLagConfig(
        hidden=(16, 16),
        minibatch_size=minibatch_size,
        update_epochs=update_epochs,
        target_kl=1e3,
        lagrange=LagrangeConfig(fixed=True),
    )
    agent = PPOLagrangian(n, 2, ppo, seed=seed)
    amap = ActionMap(F110Nominal())
    state = {
        "format": 1,
        "config": {},
        "epoch": 1,
        "steps": 100,
        "total_cost": 0.0,
        "agent": agent.state_dict(),
        "residual": None,
    }
    if with_io:
        state["policy_io"] = PolicyIO("resdob/F110Arena-v0", n, 2, amap, 0.02, 500, ppo).to_dict()
    torch.save(state, path)
    return path


@pytest.fixture
def policy_checkpoint(tmp_path):
    """Path of a small arena policy checkpoint."""
    return write_policy_checkpoint(tmp_path / "last.pt")


@pytest.fixture
def checkpoint_writer():
    """:func:`write_policy_checkpoint`, for tests that need odd checkpoints."""
    return write_policy_checkpoint
