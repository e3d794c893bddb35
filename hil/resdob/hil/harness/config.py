"""What a harness is configured with: its limits (:class:`HarnessConfig`) and its injected parts (:class:`Method`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from resdob.core import (
    BatchSafetyFilter,
    ControlAffineModel,
    DisturbanceObserver,
    FloatArray,
    InvalidInputError,
    Policy,
    ResdobError,
    ResidualModel,
    SafetySpec,
    TimeNs,
    option,
    seconds_to_ns,
)
from resdob.estimation import InputLag
from resdob.firmware_bridge import DriveCommand
from resdob.hil.agent import OnCarAgent
from resdob.hil.limits import check_range

TELEMETRY = ("POSE", "TWIST", "IMU")
"""Frames the state is built from; all three must be fresh."""

MAX_EVENTS_PER_STEP = 8
"""Events of one kind logged per period at most (a flood of rejections is counted, not logged frame by frame)."""


class NotArmedError(ResdobError):
    """Refusal to drive a real bus without an explicit arm flag."""


def _in(name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    check_range("HarnessConfig", name, value, lo, hi, unit)


@dataclass(frozen=True)
class HarnessConfig:
    """Loop rate, watchdog limits and safety reactions."""

    rate_hz: float = option(100.0, help="Control loop rate (Hz), 50–100.")
    stale_timeout_ms: float = option(100.0, help="Telemetry older than this triggers brake + e-stop (ms).")
    brake_current_a: float = option(20.0, help="Brake current sent on e-stop (A).")
    controller_id: int = option(0, help="VESC controller id of the drive motor.")
    max_frames_per_cycle: int = option(
        1024, help="Frames handled per period at most; an older backlog is dropped (counted and logged)."
    )
    latch_estop: bool = option(True, help="Keep the e-stop until the run ends (else recover on fresh telemetry).")
    recover_periods: int = option(50, help="Fresh periods before a stale e-stop clears when not latched.")
    arm: bool = option(False, help="Allow a non-virtual (real) bus: the car will move.")
    train_every: int = option(0, help="Online residual update every N new measurements (0: no online training).")
    train_batch: int = option(64, help="Transitions per online residual update.")
    max_speed_mps: float = option(
        6.0, help="Fastest the car can move (m/s): a pose further from the last than this allows is a jump."
    )
    pose_jump_margin_m: float = option(0.05, help="Localisation noise allowed on top of max-speed motion (m).")
    deadline_budget: int = option(
        10,
        help="Missed deadlines tolerated within any 1 s; one more brakes and e-stops (reason deadline). "
        "At or above the loop rate it never trips (bench rigs only).",
    )

    def __post_init__(self) -> None:
        _in("rate_hz", self.rate_hz, 50.0, 100.0, " Hz")
        _in("stale_timeout_ms", self.stale_timeout_ms, 1e-3, 10_000.0, " ms")
        if not (0 < self.brake_current_a <= 200):
            raise InvalidInputError(f"HarnessConfig: brake_current_a must be in (0, 200] A, got {self.brake_current_a}")
        _in("controller_id", self.controller_id, 0, 255)
        _in("max_frames_per_cycle", self.max_frames_per_cycle, 16, 65_536)
        _in("recover_periods", self.recover_periods, 1, 1_000_000)
        _in("train_every", self.train_every, 0, 1_000_000)
        _in("train_batch", self.train_batch, 1, 100_000)
        _in("max_speed_mps", self.max_speed_mps, 0.1, 100.0, " m/s")
        _in("pose_jump_margin_m", self.pose_jump_margin_m, 0.0, 10.0, " m")
        _in("deadline_budget", self.deadline_budget, 0, 10_000)

    @property
    def period_ns(self) -> TimeNs:
        """Loop period in ns."""
        return seconds_to_ns(1.0 / self.rate_hz)

    @property
    def stale_timeout_ns(self) -> TimeNs:
        """Stale-telemetry limit in ns."""
        return seconds_to_ns(self.stale_timeout_ms / 1000.0)


def f110_command(u: FloatArray) -> DriveCommand:
    """F1/10 nominal controls ``[c_v, tan δ]`` → speed and steering angle."""
    return DriveCommand(speed_mps=float(u[0]), steer_rad=math.atan(float(u[1])))


@dataclass
class Method:
    """The injected parts of one method (Algorithm 1 without the RL update).

    Attributes:
        policy: Nominal action ``u_RL`` from an observation.
        model: Nominal model (dimensions and bounds).
        specs: Safety sets of the arena.
        observer: DOB, or ``None`` for methods without one.
        residual: Residual model shared with observer/filter, or ``None``.
        safety_filter: CBF filter, or ``None`` (PPO-Lag: the action is only clipped).
        observation: State (and time) → policy observation.
        command: Filtered control → drive command.
        name: Method name for logs.
        agent: A learnt policy (:class:`~resdob.hil.agent.OnCarAgent`) that replaces ``policy``
            and may train on the car, or ``None``.
        input_lag: The actuators' lag the observer and filter model, or ``None`` (the held
            command); the on-car residual then learns from the lagged input too.
    """

    policy: Policy
    model: ControlAffineModel
    specs: tuple[SafetySpec, ...]
    observer: DisturbanceObserver | None = None
    residual: ResidualModel | None = None
    safety_filter: BatchSafetyFilter[Any] | None = None
    observation: Callable[[FloatArray, TimeNs], FloatArray] = field(default=lambda x, t: x)
    command: Callable[[FloatArray], DriveCommand] = field(default=f110_command)
    name: str = "custom"
    agent: OnCarAgent | None = None
    input_lag: InputLag | None = None
