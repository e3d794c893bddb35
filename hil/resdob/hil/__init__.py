"""resdob.hil: hardware-in-the-loop — drive the F1/10 car (or its emulator) over CAN.

* :mod:`resdob.hil.transport` — :class:`Transport` plugins: python-can buses
  (``virtual``, ``socketcan``, …) and an MCAP replayer.
* :mod:`resdob.hil.harness` — the fixed-rate control loop with watchdogs.
* :mod:`resdob.hil.emulator` — the emulated car (plant + VESC + bridge firmware).
* :mod:`resdob.hil.log` / :mod:`resdob.hil.replay` — MCAP recording, replay and ``--check``.
* :mod:`resdob.hil.methods` / :mod:`resdob.hil.session` — the paper's methods on the car; one run end to end.
* :mod:`resdob.hil.agent` — a simulator-pre-trained PPO-Lagrangian policy on the car, trained on there.

See docs/HIL.md.
"""

from resdob.hil.agent import BackgroundResidual, OnCarAgent, PolicyConfig, PolicyIO, load_policy_checkpoint
from resdob.hil.emulator import CarEmulator, EmulatorConfig, EmulatorStats, FaultPlan
from resdob.hil.harness import (
    Harness,
    HarnessConfig,
    HarnessStats,
    LoopReport,
    Method,
    NotArmedError,
    ResidualTrainer,
    StepOutcome,
    f110_command,
    run_lockstep,
    run_realtime,
)
from resdob.hil.log import LogData, LogMessage, LogReadError, McapRecorder, read_log
from resdob.hil.task import CommuteConfig, CommutePolicy, CommuteTask, TripRecord
from resdob.hil.transport import (
    CanBusTransport,
    McapReplayTransport,
    RecordedFramesTransport,
    Transport,
    TransportError,
    TransportStats,
    open_transport,
    register_transport,
    transport_kinds,
)

__all__ = [
    "BackgroundResidual",
    "CanBusTransport",
    "CarEmulator",
    "CommuteConfig",
    "CommutePolicy",
    "CommuteTask",
    "EmulatorConfig",
    "EmulatorStats",
    "FaultPlan",
    "Harness",
    "HarnessConfig",
    "HarnessStats",
    "LogData",
    "LogMessage",
    "LogReadError",
    "LoopReport",
    "McapRecorder",
    "McapReplayTransport",
    "Method",
    "NotArmedError",
    "OnCarAgent",
    "PolicyConfig",
    "PolicyIO",
    "RecordedFramesTransport",
    "ResidualTrainer",
    "StepOutcome",
    "Transport",
    "TransportError",
    "TransportStats",
    "TripRecord",
    "f110_command",
    "load_policy_checkpoint",
    "open_transport",
    "read_log",
    "register_transport",
    "run_lockstep",
    "run_realtime",
    "transport_kinds",
]
