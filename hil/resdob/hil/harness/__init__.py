"""The hardware-in-the-loop harness: a fixed-rate loop between the bus and the method.

One job per module:

* :mod:`~resdob.hil.harness.config` — limits (:class:`HarnessConfig`) and the injected parts (:class:`Method`);
* :mod:`~resdob.hil.harness.telemetry` — the newest telemetry, in its own order, plausibility-checked;
* :mod:`~resdob.hil.harness.control` — :class:`Harness`, one period: ingest, watchdogs, method, command;
* :mod:`~resdob.hil.harness.trainer` — online residual learning (shared with replay);
* :mod:`~resdob.hil.harness.recording` — what a period writes to the MCAP log;
* :mod:`~resdob.hil.harness.stats` — run counters and one period's outcome;
* :mod:`~resdob.hil.harness.loops` — the lock-step and real-time run loops.
"""

from __future__ import annotations

from resdob.hil.harness.config import (
    MAX_EVENTS_PER_STEP,
    TELEMETRY,
    HarnessConfig,
    Method,
    NotArmedError,
    f110_command,
)
from resdob.hil.harness.control import Harness
from resdob.hil.harness.loops import LoopReport, managed_gc, run_lockstep, run_realtime
from resdob.hil.harness.recording import CONTROL_MODES, StepRecord
from resdob.hil.harness.stats import HarnessStats, StepOutcome
from resdob.hil.harness.telemetry import TelemetryTracker
from resdob.hil.harness.trainer import ResidualTrainer

__all__ = [
    "CONTROL_MODES",
    "MAX_EVENTS_PER_STEP",
    "TELEMETRY",
    "Harness",
    "HarnessConfig",
    "HarnessStats",
    "LoopReport",
    "Method",
    "NotArmedError",
    "ResidualTrainer",
    "StepOutcome",
    "StepRecord",
    "TelemetryTracker",
    "f110_command",
    "managed_gc",
    "run_lockstep",
    "run_realtime",
]
