"""One HIL run end to end: bus, (emulated) car, method, harness, recording, clean stop.

Used by ``resdob hil run``, by the CI-log generator and by the tests. With
``emulate`` the car is a :class:`~resdob.hil.emulator.CarEmulator` on the same
virtual channel — stepped on a shared ManualClock (``lockstep``: deterministic,
faster than real time) or as a real-time thread. Without it the harness talks
to whatever is on the bus (the car on ``socketcan``; that needs ``arm``).
"""

from __future__ import annotations

import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from resdob.core import InvalidInputError, ManualClock, MonotonicClock, config_to_dict, seconds_to_ns
from resdob.hil.agent import OnCarAgent, PolicyConfig, load_policy_checkpoint
from resdob.hil.emulator import CarEmulator, EmulatorConfig, FaultPlan
from resdob.hil.foxglove import FoxgloveTopics
from resdob.hil.harness import Harness, HarnessConfig, NotArmedError, StepOutcome, run_lockstep, run_realtime
from resdob.hil.limits import check_range
from resdob.hil.log import McapRecorder
from resdob.hil.methods import MethodConfig, WorldConfig, build_method, build_plant
from resdob.hil.task import CommuteTask
from resdob.hil.transport import CanBusTransport
from resdob.sim import arena

LOG_FORMAT = 1
MAX_DURATION_S = 7 * 24 * 3600.0
"""Longest run a session accepts (a week): ``--duration inf`` or ``1e30`` is a typo, not a plan."""

STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
"""Signals that end a run cleanly: between two periods, then brake, ESTOP and a finished log."""


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], signal.Signals | None]]:
    """While inside, SIGINT/SIGTERM/SIGHUP only note that a stop was asked; yields who asked (or ``None``).

    The run loop polls it between periods, so a signal never cuts a period (or its log
    records) in half. Outside the main thread (where handlers cannot be set) nothing changes.
    """
    got: list[signal.Signals] = []
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        got.append(signal.Signals(signum))

    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield lambda: got[0] if got else None
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@dataclass(frozen=True)
class SessionSpec:
    """Everything that defines a run (all of it goes into the log's metadata)."""

    method: MethodConfig = field(default_factory=MethodConfig)
    harness: HarnessConfig = field(default_factory=HarnessConfig)
    emulator: EmulatorConfig = field(default_factory=EmulatorConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    faults: FaultPlan = field(default_factory=FaultPlan)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    interface: str = "virtual"
    channel: str = ""
    emulate: bool = True
    lockstep: bool = True
    duration_s: float = 30.0

    def __post_init__(self) -> None:
        check_range("SessionSpec", "duration_s", self.duration_s, 1e-3, MAX_DURATION_S, " s")
        if not self.interface:
            raise InvalidInputError("SessionSpec: interface must be named (virtual, socketcan, ...)")

    @property
    def learn_in_background(self) -> bool:
        """Whether learning runs in background threads (real-time runs, unless ``worker`` says otherwise)."""
        return self.policy.background(self.emulate and self.lockstep)

    def metadata(self) -> dict[str, Any]:
        """The run's configuration as log metadata."""
        return {
            "format": LOG_FORMAT,
            "method_config": config_to_dict(self.method),
            "harness_config": config_to_dict(self.harness),
            "emulator_config": config_to_dict(self.emulator),
            "world_config": config_to_dict(self.world),
            "faults": config_to_dict(self.faults),
            "policy_config": config_to_dict(self.policy),
            "learn_in_background": self.learn_in_background,
            "interface": self.interface,
            "emulated": self.emulate,
            "lockstep": self.lockstep,
            "duration_s": self.duration_s,
            "robot_radius": self.method.robot_radius,
            "specs": [config_to_dict(s) for s in arena.SPECS],
            "resdob_version": _version(),
        }


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("resdob")
    except PackageNotFoundError:  # a source tree on PYTHONPATH without the installed metadata
        return "unknown"


def start_wall_ns(*, lockstep: bool) -> int:
    """The wall-clock start stamped on a recorded run, integer ns since the epoch.

    A lock-step run takes ``SOURCE_DATE_EPOCH`` (seconds, the reproducible-builds
    convention) when it is set, so that regenerating a log reproduces it byte for
    byte; otherwise, and always in real time, the current time.

    Raises:
        InvalidInputError: ``SOURCE_DATE_EPOCH`` is not a non-negative integer.
    """
    raw = os.environ.get("SOURCE_DATE_EPOCH")
    if not lockstep or raw is None:
        return time.time_ns()
    if not raw.strip().isdigit():
        raise InvalidInputError(f"SOURCE_DATE_EPOCH must be a non-negative integer (seconds), got {raw!r}")
    return int(raw) * 1_000_000_000


def foxglove_topics(spec: SessionSpec) -> FoxgloveTopics:
    """The Foxglove channels of a run in the arena."""
    return FoxgloveTopics(
        arena.SPECS,
        arena.GOALS,
        goal_radius=arena.GOAL_RADIUS_M,
        robot_radius=spec.method.robot_radius,
        wall_half_length=arena.HALF_SIDE_M,
    )


def run_session(spec: SessionSpec, record: str | Path | None = None, *, quiet: bool = True) -> dict[str, Any]:
    """Run one session; returns a JSON-ready summary (task table, harness counters)."""
    if spec.emulate and spec.interface != "virtual":
        raise InvalidInputError("--emulate needs --interface virtual (the emulator lives on a virtual bus)")
    if spec.emulate and spec.emulator.controller_id != spec.harness.controller_id:
        raise InvalidInputError(
            f"--emu-controller-id {spec.emulator.controller_id} != --controller-id {spec.harness.controller_id}: "
            "the emulated VESC would ignore every command"
        )
    if spec.interface == "virtual" and not spec.emulate:
        raise InvalidInputError(
            "--interface virtual without --emulate: nothing else is on an in-process virtual bus, so the car "
            "would never answer (every step an e-stop); add --emulate, or name the car's bus (--interface socketcan)"
        )
    if spec.interface != "virtual" and not spec.harness.arm:
        # refuse before the bus is even opened: nothing may reach a real car unarmed
        raise NotArmedError(
            f"refusing to start on {spec.interface}:{spec.channel or '?'}: not a virtual bus and the car would move; "
            "pass --arm once the car is on its stand or in a cleared arena"
        )
    channel = spec.channel or f"resdob-{uuid.uuid4().hex[:12]}"
    clock: ManualClock | MonotonicClock = ManualClock(0) if (spec.emulate and spec.lockstep) else MonotonicClock()
    task = CommuteTask()
    method = build_method(spec.method, spec.harness.period_ns, task)
    if spec.policy.checkpoint is not None:
        agent, io = load_policy_checkpoint(spec.policy.checkpoint)
        method.agent = OnCarAgent(
            agent,
            io,
            goal=lambda: task.goal,
            period_ns=spec.harness.period_ns,
            config=spec.policy,
            background=spec.learn_in_background,
        )
    host = CanBusTransport(spec.interface, channel, clock=clock)  # a failed bus start touches no file
    car_bus: CanBusTransport | None = None
    recorder: McapRecorder | None = None
    emulator = None
    harness: Harness | None = None
    wall0 = time.perf_counter()
    outcomes = {"driving": 0, "estop": 0, "waiting": 0}

    def on_step(out: StepOutcome) -> None:
        if not quiet and harness is not None and harness.stats.steps == 1:
            print("  loop running", flush=True)
        outcomes[out.mode] = outcomes.get(out.mode, 0) + 1
        if not quiet and out.events:
            for e in out.events:
                if e.startswith("estop") or e in ("flood", "uncertified"):
                    print(f"  t={out.t_ns / 1e9:7.3f} s  {e}")

    report = None
    stopped_by: signal.Signals | None = None
    try:
        car_bus = CanBusTransport("virtual", channel, clock=clock) if spec.emulate else None
        if car_bus is not None:
            emulator = CarEmulator(car_bus, build_plant(spec.world), clock, spec.emulator, spec.faults)
        if record is not None:
            # log times on the wall clock: clock zero (lock step) or now (monotonic) is the run's start
            wall0_ns = start_wall_ns(lockstep=isinstance(clock, ManualClock))
            offset_ns = wall0_ns - clock.now_ns()
            meta = {**spec.metadata(), "start_wall_ns": wall0_ns, "log_time_offset_ns": offset_ns}
            recorder = McapRecorder(record, meta, time_offset_ns=offset_ns, foxglove_topics=foxglove_topics(spec))
        harness = Harness(
            host,
            method,
            clock,
            spec.harness,
            recorder=recorder,
            task=task,
            learn_in_background=spec.learn_in_background,
        )
        duration_ns = seconds_to_ns(spec.duration_s)
        with stop_on_signals() as asked:

            def should_stop() -> bool:
                return asked() is not None

            try:
                if emulator is not None and isinstance(clock, ManualClock):
                    report = run_lockstep(
                        harness, emulator, clock, duration_ns, on_step=on_step, should_stop=should_stop
                    )
                else:
                    if emulator is not None:
                        emulator.start()
                    report = run_realtime(harness, duration_ns, on_step=on_step, should_stop=should_stop)
            finally:
                stopped_by = asked()
                harness.shutdown("brake" if stopped_by is None else f"signal {stopped_by.name}")
    finally:
        if harness is not None:
            harness.shutdown()
        if emulator is not None and not isinstance(clock, ManualClock):
            emulator.stop()
        if recorder is not None:
            recorder.close(keep=harness is not None and harness.stats.steps > 0)
        host.close()
        if car_bus is not None:
            car_bus.close()
    wall = time.perf_counter() - wall0
    stats = harness.stats.to_dict() if harness is not None else {}
    summary: dict[str, Any] = {
        "method": spec.method.method,
        "duration_s": spec.duration_s,
        "wall_s": wall,
        "steps": report.steps if report else 0,
        "modes": outcomes,
        **task.summary(),
        "harness": stats,
        "record": str(record) if record is not None else None,
    }
    if stopped_by is not None:
        summary["interrupted"] = stopped_by.name
        summary["exit_code"] = 128 + int(stopped_by)
        if not quiet:
            print(f"  stopped by {stopped_by.name}: braked, e-stop sent, log finished")
    learning: dict[str, Any] = {}
    if method.agent is not None:
        learning["policy"] = method.agent.summary()
    if harness is not None and harness.trainer is not None:
        bg = harness.background_residual
        learning["residual"] = {
            "updates": bg.applied if bg is not None else harness.trainer.updates,
            "submitted": bg.submitted if bg is not None else harness.trainer.updates,
            "worker": "thread" if bg is not None else "inline",
        }
    summary["learning"] = learning
    if emulator is not None:
        es = emulator.stats
        summary["emulator"] = {
            "commands": es.commands,
            "rejected": es.rejected,
            "telemetry_sent": es.telemetry_sent,
            "timeouts": es.timeouts,
            "estops": es.estops,
            "faults_injected": dict(es.faults_injected),
        }
    if report is not None and report.period_jitter_ns:
        import numpy as np

        j = np.asarray(report.period_jitter_ns, dtype=float) / 1e3
        summary["period_jitter_us"] = {"p50": float(np.percentile(j, 50)), "p99": float(np.percentile(j, 99))}
    return summary
