"""The two ways to run a harness: lock-step with an emulator on a ManualClock, or in real time.

The real-time loop keeps its latency bounded: the garbage collector never runs
on its own during the loop (a generation-2 pass over a start-up heap took
longer than several periods); the objects of start-up are frozen out of it, and
the loop collects the young generations itself, in the idle time after a
period's work and only when the next period is not due yet.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from resdob.core import ManualClock, TimeNs
from resdob.hil.harness.control import Harness
from resdob.hil.harness.stats import StepOutcome

GC_YOUNG_EVERY = 10
"""Periods between the loop's own generation-1 collections (generation 0 goes every period)."""


@dataclass
class LoopReport:
    """What a run loop did.

    Attributes:
        steps: Periods run.
        duration_ns: Clock time covered.
        period_jitter_ns: Start-time error of each period vs its schedule (real time only).
        deadline_missed: Periods that started more than one period late.
        stopped: Whether ``should_stop`` ended the loop before ``duration_ns``.
        gc_collections: Collections the loop ran itself, in idle time (real time only).
    """

    steps: int
    duration_ns: TimeNs
    period_jitter_ns: list[int] = field(default_factory=list)
    deadline_missed: int = 0
    stopped: bool = False
    gc_collections: int = 0


def run_lockstep(
    harness: Harness,
    emulator: Any,
    clock: ManualClock,
    duration_ns: TimeNs,
    on_step: Callable[[StepOutcome], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> LoopReport:
    """Harness and emulator in lock-step on one ManualClock: deterministic, faster than real time.

    Per period: the harness steps, the emulator takes the commands, the clock
    advances one period and the emulator integrates up to it (sending the
    telemetry that falls due). ``should_stop`` is asked between periods, so a
    stop never cuts one in half.
    """
    period = harness.period_ns
    t_end = clock.now_ns() + int(duration_ns)
    emulator.advance_to(clock.now_ns())
    report = LoopReport(steps=0, duration_ns=int(duration_ns))
    while clock.now_ns() < t_end:
        if should_stop is not None and should_stop():
            report.stopped = True
            break
        out = harness.step()
        if on_step is not None:
            on_step(out)
        emulator.poll()
        clock.advance(period)
        emulator.advance_to(clock.now_ns())
        report.steps += 1
    return report


SWITCH_INTERVAL_S = 0.0005
"""GIL switch interval inside the real-time loop: a busy thread (the emulator, a learner, a babbling
bus) hands the interpreter back within this long instead of Python's default 5 ms."""


@contextmanager
def managed_gc() -> Iterator[None]:
    """No automatic collections inside; the start-up heap frozen out of later ones; a short GIL
    switch interval; all restored after."""
    was_enabled = gc.isenabled()
    interval = sys.getswitchinterval()
    gc.collect()
    gc.freeze()
    gc.disable()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        yield
    finally:
        sys.setswitchinterval(interval)
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def run_realtime(
    harness: Harness,
    duration_ns: TimeNs,
    *,
    sleep: Callable[[float], None] = time.sleep,
    on_step: Callable[[StepOutcome], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    manage_gc: bool = True,
) -> LoopReport:
    """Fixed-rate loop in real time on the harness's clock (a monotonic clock).

    Sleeps to each period's scheduled start; a period that starts more than one
    period late is skipped and counted as a missed deadline (the schedule is
    never allowed to drift, and the harness's deadline budget sees every miss).
    ``should_stop`` is asked between periods.

    Args:
        harness: The loop body.
        duration_ns: How long to run.
        sleep: Sleep function (a test's fake clock advances in it).
        on_step: Called with each period's outcome.
        should_stop: Polled before each period; ``True`` ends the run.
        manage_gc: Run under :func:`managed_gc`, collecting only in idle time.
    """
    clock = harness.clock
    period = harness.period_ns
    report = LoopReport(steps=0, duration_ns=int(duration_ns))
    with managed_gc() if manage_gc else _no_gc_management():
        t0 = clock.now_ns()
        k = 0
        while True:
            due = t0 + k * period
            if due - t0 >= duration_ns:
                break
            if should_stop is not None and should_stop():
                report.stopped = True
                break
            now = clock.now_ns()
            while now < due:
                # sleep to ~0.1 ms before the tick, then yield-spin (sleep(0)) for a tight start
                remaining = (due - now) / 1e9
                sleep(remaining - 100e-6 if remaining > 200e-6 else 0.0)
                now = clock.now_ns()
            late = now - due
            if late > period:
                skipped = int(late // period)
                report.deadline_missed += skipped
                harness.note_missed(now, skipped)
                k += skipped
                continue
            report.period_jitter_ns.append(int(late))
            out = harness.step()
            report.steps += 1
            if on_step is not None:
                on_step(out)
            k += 1
            if manage_gc and clock.now_ns() < t0 + k * period:
                gc.collect(1 if report.steps % GC_YOUNG_EVERY == 0 else 0)
                report.gc_collections += 1
    return report


@contextmanager
def _no_gc_management() -> Iterator[None]:
    yield
