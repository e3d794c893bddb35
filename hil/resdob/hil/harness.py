"""The hardware-in-the-loop harness: a fixed-rate loop between the bus and the method.

Each period it drains the bus, decodes telemetry (rejecting and counting
unknown ids, bad lengths and non-finite values — none of them is ever acted
upon), builds the state ``[x, y, θ, v_x, v_y, ω]`` from POSE, TWIST and the IMU
yaw rate, runs policy → observer → filter (the residual is inside both, and
optionally learns online), and sends SET_RPM + SERVO_CMD + HOST_HEARTBEAT.

Watchdogs, all failing safe:

* stale telemetry (any of POSE/TWIST/IMU older than ``stale_timeout_ms``):
  SET_CURRENT_BRAKE and an ESTOP frame in that same period, so within one
  period of the timeout expiring;
* an e-stop from the car, or an exception in a component: the same;
* overrun periods (the loop started late or computed for longer than a
  period) are counted as missed deadlines.

An e-stop latches (the default): the harness keeps braking and re-sending
ESTOP until it stops. With ``latch_estop=False`` a stale-telemetry e-stop
clears after ``recover_periods`` periods of fresh telemetry.

Every part is injected — the transport, the clock, the policy, the observer,
the residual, the filter — so the same loop drives a car, an emulator or a
replayed log.
"""

from __future__ import annotations

import math
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from resdob.core import (
    Clock,
    ControlAffineModel,
    DisturbanceEstimate,
    DisturbanceObserver,
    FilterResult,
    FloatArray,
    InvalidInputError,
    ManualClock,
    Policy,
    ResdobError,
    ResidualModel,
    SafetyContext,
    SafetyFilter,
    SafetySpec,
    TimeNs,
    TransitionBatch,
    option,
    seconds_to_ns,
)
from resdob.firmware_bridge import (
    CAR_TX,
    CanFrame,
    Codec,
    Decoded,
    DriveCommand,
    FrameRejected,
    encode_drive,
    encode_estop,
    encode_host_heartbeat,
)
from resdob.hil.agent import BackgroundResidual, OnCarAgent
from resdob.hil.log import McapRecorder
from resdob.hil.transport import Transport
from resdob.learning import MLPResidual

TELEMETRY = ("POSE", "TWIST", "IMU")
"""Frames the state is built from; all three must be fresh."""

MAX_EVENTS_PER_STEP = 8


class NotArmedError(ResdobError):
    """Refusal to drive a real bus without an explicit arm flag."""


@dataclass(frozen=True)
class HarnessConfig:
    """Loop rate, watchdog limits and safety reactions."""

    rate_hz: float = option(100.0, help="Control loop rate (Hz), 50–100.")
    stale_timeout_ms: float = option(100.0, help="Telemetry older than this triggers brake + e-stop (ms).")
    brake_current_a: float = option(20.0, help="Brake current sent on e-stop (A).")
    controller_id: int = option(0, help="VESC controller id of the drive motor.")
    max_frames_per_cycle: int = option(1024, help="Frames drained per period at most; more counts as a flood.")
    latch_estop: bool = option(True, help="Keep the e-stop until the run ends (else recover on fresh telemetry).")
    recover_periods: int = option(50, help="Fresh periods before a stale e-stop clears when not latched.")
    arm: bool = option(False, help="Allow a non-virtual (real) bus: the car will move.")
    train_every: int = option(0, help="Online residual update every N new measurements (0: no online training).")
    train_batch: int = option(64, help="Transitions per online residual update.")

    def __post_init__(self) -> None:
        if not (50.0 <= self.rate_hz <= 100.0):
            raise InvalidInputError(f"HarnessConfig: rate_hz must be in [50, 100], got {self.rate_hz}")
        if not (self.stale_timeout_ms > 0 and math.isfinite(self.stale_timeout_ms)):
            raise InvalidInputError("HarnessConfig: stale_timeout_ms must be finite and > 0")
        if not (0 < self.brake_current_a <= 200):
            raise InvalidInputError("HarnessConfig: brake_current_a must be in (0, 200] A")
        if not (0 <= self.controller_id <= 255):
            raise InvalidInputError("HarnessConfig: controller_id must be 0..255")
        if self.max_frames_per_cycle < 16 or self.recover_periods < 1:
            raise InvalidInputError("HarnessConfig: max_frames_per_cycle ≥ 16 and recover_periods ≥ 1")
        if self.train_every < 0 or self.train_batch < 1:
            raise InvalidInputError("HarnessConfig: train_every ≥ 0 and train_batch ≥ 1")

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
    """

    policy: Policy
    model: ControlAffineModel
    specs: tuple[SafetySpec, ...]
    observer: DisturbanceObserver | None = None
    residual: ResidualModel | None = None
    safety_filter: SafetyFilter | None = None
    observation: Callable[[FloatArray, TimeNs], FloatArray] = field(default=lambda x, t: x)
    command: Callable[[FloatArray], DriveCommand] = field(default=f110_command)
    name: str = "custom"
    agent: OnCarAgent | None = None


@dataclass
class HarnessStats:
    """Counters over a run."""

    steps: int = 0
    drive_steps: int = 0
    brake_steps: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    accepted: Counter[str] = field(default_factory=Counter)
    deadline_missed: int = 0
    watchdog_trips: int = 0
    flood_cycles: int = 0
    telemetry_gaps: int = 0
    interventions: int = 0
    filter_fallbacks: int = 0
    infeasible: int = 0
    train_updates: int = 0
    policy_updates: int = 0
    multiplier: float | None = None
    estop_reason: str | None = None
    estop_t_ns: TimeNs | None = None
    latency_ns: deque[int] = field(default_factory=lambda: deque(maxlen=200_000))
    compute_ns: deque[int] = field(default_factory=lambda: deque(maxlen=200_000))
    compute_cpu_ns: deque[int] = field(default_factory=lambda: deque(maxlen=200_000))
    """CPU time of the control thread per step (diagnostic: what the step itself computed,
    without the time it waited for the CPU or the GIL)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        lat = np.asarray(self.latency_ns, dtype=float)
        return {
            "steps": self.steps,
            "drive_steps": self.drive_steps,
            "brake_steps": self.brake_steps,
            "rejected": dict(self.rejected),
            "accepted": dict(self.accepted),
            "deadline_missed": self.deadline_missed,
            "watchdog_trips": self.watchdog_trips,
            "flood_cycles": self.flood_cycles,
            "telemetry_gaps": self.telemetry_gaps,
            "interventions": self.interventions,
            "filter_fallbacks": self.filter_fallbacks,
            "infeasible": self.infeasible,
            "train_updates": self.train_updates,
            "policy_updates": self.policy_updates,
            "multiplier": self.multiplier,
            "estop_reason": self.estop_reason,
            "compute_p50_us": _pct_us(self.compute_ns, 50),
            "compute_p99_us": _pct_us(self.compute_ns, 99),
            "compute_max_us": float(max(self.compute_ns)) / 1e3 if self.compute_ns else None,
            "compute_cpu_p99_us": _pct_us(self.compute_cpu_ns, 99),
            "compute_cpu_max_us": float(max(self.compute_cpu_ns)) / 1e3 if self.compute_cpu_ns else None,
            "latency_p50_us": float(np.percentile(lat, 50)) / 1e3 if lat.size else None,
            "latency_p99_us": float(np.percentile(lat, 99)) / 1e3 if lat.size else None,
        }


def _pct_us(values: deque[int], q: float) -> float | None:
    return float(np.percentile(np.asarray(values, dtype=float), q)) / 1e3 if values else None


@dataclass(frozen=True)
class StepOutcome:
    """What one period did.

    Attributes:
        t_ns: Period start.
        mode: ``waiting`` (no telemetry yet), ``driving`` or ``estop``.
        x: State used (``None`` when not driving).
        u_nominal: Policy action (``None`` when not driving).
        result: Filter result (``None`` when not driving or no filter).
        sent: Frames sent this period.
        events: Event kinds raised this period.
    """

    t_ns: TimeNs
    mode: str
    x: FloatArray | None
    u_nominal: FloatArray | None
    result: FilterResult | None
    sent: tuple[CanFrame, ...]
    events: tuple[str, ...]


class ResidualTrainer:
    """Online residual learning from consecutive measurements (the paper's on-car training).

    Each new measurement ``x`` at ``t`` with the control applied since the
    previous one forms a transition; every ``every`` transitions the residual
    takes one update on the last ``batch`` of them. Replay runs the same object
    on the logged measurements, so it reproduces the updates.
    """

    def __init__(self, residual: ResidualModel, every: int, batch: int) -> None:
        if every < 1 or batch < 1:
            raise InvalidInputError("ResidualTrainer: every and batch must be ≥ 1")
        self.residual = residual
        self.every = every
        self.batch = batch
        self.updates = 0
        self.losses: list[float] = []
        self._buffer: deque[tuple[FloatArray, FloatArray, FloatArray, float]] = deque(maxlen=batch)
        self._prev: tuple[TimeNs, FloatArray] | None = None
        self._count = 0

    def would_update(self, t_ns: TimeNs, u_prev: FloatArray | None) -> bool:
        """Whether :meth:`observe` at ``t_ns`` would change the residual (replay batches around it)."""
        ok = self._prev is not None and u_prev is not None and t_ns > self._prev[0]
        return bool(ok and (self._count + 1) % self.every == 0)

    def collect(self, t_ns: TimeNs, x: FloatArray, u_prev: FloatArray | None) -> TransitionBatch | None:
        """Add the measurement; returns the batch of the update that is due now, if one is."""
        prev, self._prev = self._prev, (t_ns, np.array(x, dtype=np.float64))
        if prev is None or u_prev is None or t_ns <= prev[0]:
            return None
        self._buffer.append((prev[1], np.array(u_prev, dtype=np.float64), self._prev[1], (t_ns - prev[0]) / 1e9))
        self._count += 1
        if self._count % self.every:
            return None
        rows = list(self._buffer)
        return TransitionBatch(
            x=np.stack([r[0] for r in rows]),
            u=np.stack([r[1] for r in rows]),
            x_next=np.stack([r[2] for r in rows]),
            dt_s=np.array([r[3] for r in rows]),
        )

    def observe(self, t_ns: TimeNs, x: FloatArray, u_prev: FloatArray | None) -> float | None:
        """Add the measurement and run the update that is due in place; returns its loss."""
        batch = self.collect(t_ns, x, u_prev)
        if batch is None:
            return None
        loss = float(self.residual.update(batch))
        self.updates += 1
        self.losses.append(loss)
        return loss

    def reset(self) -> None:
        """Forget the previous measurement (after a gap)."""
        self._prev = None


class Harness:
    """One control loop over one transport.

    Args:
        transport: The bus (refused when not virtual and ``config.arm`` is False).
        method: Policy, model, observer, residual, filter and their glue.
        clock: Time source (:class:`~resdob.core.ManualClock` in tests and lockstep runs).
        config: Rates and watchdog limits.
        recorder: Optional MCAP recorder; also tapped onto the transport.
        task: Optional task hook ``(t_ns, x) -> dict`` (goal, reward, cost, ...) logged each period;
            called before the policy, so the policy sees the goal the task targets now.
        learn_in_background: Run the online residual updates (and the agent's, see
            :class:`~resdob.hil.agent.OnCarAgent`) in a background thread, swapping the new
            weights in between steps, instead of inside the step (real-time runs).

    Raises:
        NotArmedError: A real bus without ``arm``.
    """

    def __init__(
        self,
        transport: Transport,
        method: Method,
        clock: Clock,
        config: HarnessConfig | None = None,
        recorder: McapRecorder | None = None,
        task: Callable[[TimeNs, FloatArray], dict[str, Any]] | None = None,
        *,
        learn_in_background: bool = False,
    ) -> None:
        self.config = config or HarnessConfig()
        if not transport.is_virtual and not self.config.arm:
            raise NotArmedError(
                f"refusing to start on {transport.name}: it is not a virtual bus and the car would move; "
                "pass --arm (HarnessConfig.arm=True) once the car is on its stand or in a cleared arena"
            )
        self.transport = transport
        self.method = method
        self.clock = clock
        self.recorder = recorder
        self.task = task
        if recorder is not None:
            transport.taps.append(recorder.frame)
        self.codec = Codec(controller_id=self.config.controller_id, accept=CAR_TX)
        self.stats = HarnessStats()
        self._period = self.config.period_ns
        self._stale = self.config.stale_timeout_ns
        self._start: TimeNs | None = None
        self._latest: dict[str, Decoded] = {}
        self._last_counter: dict[str, int] = {}
        self._estop = False
        self._fresh_periods = 0
        self._hb = 0
        self._u_prev: FloatArray | None = None
        self._observer_live = False
        self._fresh_this_step = False
        self._estop_reason = "none"
        self._dob_op: tuple[str, TimeNs] = ("hold", 0)
        self._u_before: FloatArray | None = None
        self.trainer = (
            ResidualTrainer(method.residual, self.config.train_every, self.config.train_batch)
            if method.residual is not None and self.config.train_every > 0
            else None
        )
        self.background_residual: BackgroundResidual | None = None
        if self.trainer is not None and learn_in_background:
            if not isinstance(method.residual, MLPResidual):
                raise InvalidInputError("Harness: background residual training needs an MLPResidual")
            self.background_residual = BackgroundResidual(method.residual)
        self._task_rec: dict[str, Any] | None = None
        self._learning_closed = False

    # --- properties -----------------------------------------------------------------------
    @property
    def estopped(self) -> bool:
        """Whether the harness is in e-stop (braking)."""
        return self._estop

    @property
    def period_ns(self) -> TimeNs:
        """Loop period."""
        return self._period

    def shutdown(self) -> None:
        """Leave the car safe: brake and e-stop once more (Ctrl-C, end of run, crash unwinding).

        Then stops the learning workers (an update in flight is finished and swapped in).
        """
        try:
            self._brake_on_shutdown()
        finally:
            self.close_learning()

    def close_learning(self, wait: bool = True) -> None:
        """Stop the background learners (idempotent); a finished update is swapped in and logged."""
        if self._learning_closed:
            return
        self._learning_closed = True
        if self.method.agent is not None:
            self.method.agent.close(wait=wait)
        if self.background_residual is not None:
            self.background_residual.close(wait=wait)
        self._poll_learning(self.clock.now_ns())

    def _brake_on_shutdown(self) -> None:
        if self.transport.closed:
            return
        t = self.clock.now_ns()
        try:
            self._send(self._brake_frames(t, "shutdown"))
        except Exception:  # the bus may be what failed; nothing more can be done from here
            return
        if self.recorder is not None:
            self.recorder.write("/hil/events", t, {"step": self.stats.steps, "kind": "shutdown", "detail": "brake"})

    # --- one period -----------------------------------------------------------------------
    def _event(self, t_ns: TimeNs, kind: str, detail: str, events: list[str]) -> None:
        events.append(kind)
        if self.recorder is not None and events.count(kind) <= MAX_EVENTS_PER_STEP:
            self.recorder.write("/hil/events", t_ns, {"step": self.stats.steps, "kind": kind, "detail": detail})

    def _ingest(self, t_ns: TimeNs, events: list[str]) -> None:
        frames, more = self.transport.drain(self.config.max_frames_per_cycle)
        if more:
            self.stats.flood_cycles += 1
            self._event(t_ns, "flood", f"more than {self.config.max_frames_per_cycle} frames waiting", events)
        for frame in frames:
            try:
                dec = self.codec.decode(frame)
            except FrameRejected as err:
                self.stats.rejected[err.reason] += 1
                self._event(t_ns, f"rejected:{err.reason}", str(err), events)
                continue
            self.stats.accepted[dec.name] += 1
            if "counter" in dec.signals:
                c = int(dec["counter"])
                prev = self._last_counter.get(dec.name)
                if prev is not None and c != (prev + 1) & 0xFF and dec.name in TELEMETRY:
                    self.stats.telemetry_gaps += 1
                self._last_counter[dec.name] = c
            if dec.name == "ESTOP" and dec["engaged"] >= 1:
                self._trip(t_ns, "car_estop", "the car reported an e-stop", events)
            self._latest[dec.name] = dec
            if dec.name == "POSE":
                self._fresh_this_step = True

    def _trip(self, t_ns: TimeNs, reason: str, detail: str, events: list[str]) -> None:
        if not self._estop:
            self.stats.watchdog_trips += 1
            self.stats.estop_reason = reason
            self.stats.estop_t_ns = t_ns
            self._event(t_ns, f"estop:{reason}", detail, events)
        self._estop = True
        self._estop_reason = reason
        self._fresh_periods = 0
        self._observer_live = False
        if self.trainer is not None:
            self.trainer.reset()
        if self.method.agent is not None:
            self.method.agent.interrupt()

    def telemetry_age_ns(self, t_ns: TimeNs) -> TimeNs | None:
        """Age of the oldest of the latest POSE/TWIST/IMU frames (``None`` if one never came)."""
        if not all(k in self._latest for k in TELEMETRY):
            return None
        return t_ns - min(self._latest[k].t_ns for k in TELEMETRY)

    def _state(self) -> FloatArray:
        p, tw, imu = self._latest["POSE"], self._latest["TWIST"], self._latest["IMU"]
        return np.array([p["x"], p["y"], p["theta"], tw["v_x"], tw["v_y"], imu["yaw_rate"]], dtype=np.float64)

    def _send(self, frames: list[CanFrame]) -> list[CanFrame]:
        return [self.transport.send(f) for f in frames]

    def _brake_frames(self, t_ns: TimeNs, reason: str) -> list[CanFrame]:
        cmd = DriveCommand(0.0, 0.0, brake_current_a=self.config.brake_current_a)
        frames = encode_drive(self.codec, cmd, self._hb, t_ns)
        frames.append(
            encode_estop(
                self.codec, engaged=True, source="host", reason=_reason_code(reason), counter=self._hb, t_ns=t_ns
            )
        )
        frames.append(encode_host_heartbeat(self.codec, self._hb, "estop", t_ns))
        return frames

    def step(self) -> StepOutcome:
        """Run one period at ``clock.now_ns()``."""
        t = self.clock.now_ns()
        cpu0 = time.thread_time_ns()
        if self._start is None:
            self._start = t
        events: list[str] = []
        self._fresh_this_step = False
        self._task_rec = None
        self._poll_learning(t)
        self._ingest(t, events)
        age = self.telemetry_age_ns(t)
        stale = (age is None and t - self._start > self._stale) or (age is not None and age > self._stale)
        if stale and not self._estop:
            self._trip(t, "stale_telemetry", f"telemetry age {'never' if age is None else age / 1e6:.4}", events)
        elif self._estop and not stale and not self.config.latch_estop and self._estop_reason == "stale_telemetry":
            self._fresh_periods += 1
            if self._fresh_periods >= self.config.recover_periods:
                self._estop = False
                self._event(t, "estop_cleared", f"{self._fresh_periods} fresh periods", events)
                self._send(
                    [encode_estop(self.codec, engaged=False, source="host", reason="none", counter=self._hb, t_ns=t)]
                )

        x = u_nom = None
        result: FilterResult | None = None
        est: DisturbanceEstimate | None = None
        if self._estop:
            sent = self._send(self._brake_frames(t, self._estop_reason))
            mode = "estop"
            self.stats.brake_steps += 1
        elif age is None:
            cmd = DriveCommand(0.0, 0.0, brake_current_a=self.config.brake_current_a)
            frames = encode_drive(self.codec, cmd, self._hb, t)
            frames.append(encode_host_heartbeat(self.codec, self._hb, "braking", t))
            sent = self._send(frames)
            mode = "waiting"
            self.stats.brake_steps += 1
        else:
            mode = "driving"
            try:
                x, u_nom, result, est, sent = self._control(t, events)
            except Exception as err:  # a component failed: fail safe, then keep the loop alive
                self._trip(t, "fault", f"{type(err).__name__}: {err}", events)
                sent = self._send(self._brake_frames(t, "fault"))
                mode = "estop"
                self.stats.brake_steps += 1
        compute = self.clock.now_ns() - t
        latency = None
        if mode == "driving" and sent and self._fresh_this_step:
            # receive → command for the period that consumed a new pose (not the age of held data)
            latency = sent[0].t_ns - self._latest["POSE"].t_ns
            self.stats.latency_ns.append(latency)
        self.stats.compute_ns.append(compute)
        self.stats.compute_cpu_ns.append(time.thread_time_ns() - cpu0)
        missed = compute > self._period
        if missed:
            self.stats.deadline_missed += 1
        task_rec = self._task_rec if x is not None else None
        self._record(t, mode, x, u_nom, result, est, age, compute, latency, missed, task_rec)
        if self.background_residual is not None:
            self.stats.train_updates = self.background_residual.applied
        elif self.trainer is not None:
            self.stats.train_updates = self.trainer.updates
        self._hb = (self._hb + 1) & 0xFF
        self.stats.steps += 1
        return StepOutcome(t, mode, x, u_nom, result, tuple(sent), tuple(events))

    def _control(
        self, t: TimeNs, events: list[str]
    ) -> tuple[FloatArray, FloatArray, FilterResult | None, DisturbanceEstimate | None, list[CanFrame]]:
        m = self.method
        x = self._state()
        est: DisturbanceEstimate | None = None
        self._u_before = self._u_prev
        if m.observer is not None:
            if not self._observer_live or self._u_prev is None:
                m.observer.reset(t, x)
                self._observer_live = True
                est = m.observer.estimate
                self._dob_op = ("reset", t)
            elif self._fresh_this_step:
                t_meas = self._latest["POSE"].t_ns
                est = m.observer.update(t_meas, x, self._u_prev)
                self._dob_op = ("update", t_meas)
            else:
                # no new measurement this period: a held state would read as a disturbance
                est = m.observer.estimate
                self._dob_op = ("hold", t)
            if est.fault is not None:
                self._event(t, "dob_fault", est.fault, events)
        if self._fresh_this_step and self.trainer is not None:
            t_meas = self._latest["POSE"].t_ns
            if self.background_residual is None:
                self.trainer.observe(t_meas, x, self._u_prev)
            else:
                batch = self.trainer.collect(t_meas, x, self._u_prev)
                if batch is not None:
                    n = self.background_residual.submit(batch)
                    self._learning(t, "residual_submit", {"n": n, "t_meas_ns": t_meas})
        if self.task is not None:
            self._task_rec = self.task(t, x)
        if m.agent is not None:
            u_nom = np.asarray(m.agent.control(x, self._task_rec), dtype=np.float64).reshape(-1)
        else:
            u_nom = np.asarray(m.policy.act(m.observation(x, t)), dtype=np.float64).reshape(-1)
        result: FilterResult | None = None
        if m.safety_filter is not None:
            result = m.safety_filter.filter(x, u_nom, SafetyContext(specs=m.specs, t_ns=t, disturbance=est))
            u = np.asarray(result.u, dtype=np.float64)
            if result.fallback is not None:
                self.stats.filter_fallbacks += 1
                self._event(t, "filter_fallback", result.fallback, events)
            if not result.feasible:
                self.stats.infeasible += 1
            if result.intervened:
                self.stats.interventions += 1
        else:
            u = m.model.control_bounds.clip(np.nan_to_num(u_nom, nan=0.0, posinf=0.0, neginf=0.0))
        if not np.all(np.isfinite(u)):
            raise InvalidInputError(f"non-finite action {u} after the filter")
        if m.agent is not None:
            m.agent.applied(u)
        cmd = m.command(u)
        frames = encode_drive(self.codec, cmd, self._hb, t)
        frames.append(encode_host_heartbeat(self.codec, self._hb, "running", t))
        sent = self._send(frames)
        self._u_prev = u
        self.stats.drive_steps += 1
        return x, u_nom, result, est, sent

    def _learning(self, t: TimeNs, kind: str, data: dict[str, Any]) -> None:
        if self.recorder is not None:
            self.recorder.write("/hil/learning", t, {"step": self.stats.steps, "kind": kind, **data})

    def _poll_learning(self, t: TimeNs) -> None:
        """Swap in finished background updates (between steps: this step sees one set of weights)."""
        agent = self.method.agent
        if agent is not None:
            for ev in agent.poll():
                self._learning(t, ev.kind, ev.data)
            self.stats.policy_updates = agent.updates
            self.stats.multiplier = agent.multiplier
            if agent.error is not None:
                err = agent.error
                agent.error = None
                self._learning(t, "policy_update_failed", {"detail": f"{type(err).__name__}: {err}"})
        bg = self.background_residual
        if bg is not None:
            swapped = bg.poll()
            if swapped is not None:
                self._learning(t, "residual_swap", {"n": swapped[0], "loss": swapped[1]})
            if bg.error is not None:
                err, bg.error = bg.error, None
                self._learning(t, "residual_update_failed", {"detail": f"{type(err).__name__}: {err}"})

    def _record(
        self,
        t: TimeNs,
        mode: str,
        x: FloatArray | None,
        u_nom: FloatArray | None,
        result: FilterResult | None,
        est: DisturbanceEstimate | None,
        age: TimeNs | None,
        compute: TimeNs,
        latency: TimeNs | None,
        missed: bool,
        task_rec: dict[str, Any] | None,
    ) -> None:
        rec = self.recorder
        if rec is None:
            return
        k = self.stats.steps
        rec.write(
            "/hil/timing",
            t,
            {
                "step": k,
                "mode": mode,
                "period_ns": self._period,
                "compute_ns": compute,
                "latency_ns": latency,
                "telemetry_age_ns": age,
                "deadline_missed": missed,
            },
        )
        if x is None or u_nom is None:
            return
        rec.write(
            "/hil/state",
            t,
            {
                "step": k,
                "x": x,
                "fresh": self._fresh_this_step,
                "t_meas_ns": self._latest["POSE"].t_ns,
                "u_prev": self._u_before,
                "names": list(self.method.model.state_names),
            },
        )
        rec.write("/hil/policy_action", t, {"step": k, "u": u_nom})
        applied = self._u_prev if self._u_prev is not None else u_nom
        if result is not None:
            rec.write(
                "/hil/filtered_action",
                t,
                {
                    "step": k,
                    "u": result.u,
                    "applied": applied,
                    "feasible": result.feasible,
                    "slack": result.slack,
                    "solver": result.solver,
                    "fallback": result.fallback,
                    "intervention": result.intervention,
                    "intervened": result.intervened,
                },
            )
            h = np.asarray(result.barriers, dtype=float)
            rec.write("/hil/barriers", t, {"step": k, "h": h, "min": float(h.min()) if h.size else math.inf})
        else:
            rec.write(
                "/hil/filtered_action",
                t,
                {
                    "step": k,
                    "u": applied,
                    "applied": applied,
                    "feasible": True,
                    "slack": 0.0,
                    "solver": "none",
                    "fallback": None,
                    "intervention": 0.0,
                    "intervened": False,
                },
            )
        if est is not None:
            op, t_op = self._dob_op
            rec.write(
                "/hil/dob",
                t,
                {
                    "step": k,
                    "op": op,
                    "t_op_ns": t_op,
                    "d_hat": est.d_hat,
                    "bound": est.bound,
                    "fault": est.fault,
                },
            )
        if task_rec is not None:
            rec.write("/hil/task", t, {"step": k, **task_rec})


def _reason_code(reason: str) -> str:
    return {"car_estop": "operator", "fault": "fault"}.get(reason, reason)


# --- loops ---------------------------------------------------------------------------------


@dataclass
class LoopReport:
    """What a run loop did.

    Attributes:
        steps: Periods run.
        duration_ns: Clock time covered.
        period_jitter_ns: Start-time error of each period vs its schedule (real time only).
        deadline_missed: Periods that started more than one period late.
    """

    steps: int
    duration_ns: TimeNs
    period_jitter_ns: list[int] = field(default_factory=list)
    deadline_missed: int = 0


def run_lockstep(
    harness: Harness,
    emulator: Any,
    clock: ManualClock,
    duration_ns: TimeNs,
    on_step: Callable[[StepOutcome], None] | None = None,
) -> LoopReport:
    """Harness and emulator in lock-step on one ManualClock: deterministic, faster than real time.

    Per period: the harness steps, the emulator takes the commands, the clock
    advances one period and the emulator integrates up to it (sending the
    telemetry that falls due).
    """
    period = harness.period_ns
    t_end = clock.now_ns() + int(duration_ns)
    emulator.advance_to(clock.now_ns())
    steps = 0
    while clock.now_ns() < t_end:
        out = harness.step()
        if on_step is not None:
            on_step(out)
        emulator.poll()
        clock.advance(period)
        emulator.advance_to(clock.now_ns())
        steps += 1
    return LoopReport(steps=steps, duration_ns=int(duration_ns))


def run_realtime(
    harness: Harness,
    duration_ns: TimeNs,
    *,
    sleep: Callable[[float], None] = time.sleep,
    on_step: Callable[[StepOutcome], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> LoopReport:
    """Fixed-rate loop in real time on the harness's clock (a monotonic clock).

    Sleeps to each period's scheduled start; a period that starts more than one
    period late is skipped and counted as a missed deadline (the schedule is
    never allowed to drift).
    """
    clock = harness.clock
    period = harness.period_ns
    t0 = clock.now_ns()
    k = 0
    report = LoopReport(steps=0, duration_ns=int(duration_ns))
    while True:
        due = t0 + k * period
        if due - t0 >= duration_ns or (should_stop is not None and should_stop()):
            break
        now = clock.now_ns()
        while now < due:
            # sleep to ~0.1 ms before the tick, then yield-spin (sleep(0)) for a tight start
            remaining = (due - now) / 1e9
            sleep(remaining - 100e-6 if remaining > 200e-6 else 0.0)
            now = clock.now_ns()
        late = now - due
        if late > period:
            skipped = late // period
            report.deadline_missed += int(skipped)
            harness.stats.deadline_missed += int(skipped)
            k += int(skipped)
            continue
        report.period_jitter_ns.append(int(late))
        out = harness.step()
        report.steps += 1
        if on_step is not None:
            on_step(out)
        k += 1
    return report
