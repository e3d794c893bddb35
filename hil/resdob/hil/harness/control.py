"""One control loop over one transport: telemetry in, certified commands (or a brake) out.

Each period drains the bus (bounded: a backlog beyond ``max_frames_per_cycle``
is dropped, counted and logged), decodes telemetry (rejecting and counting
unknown ids, bad lengths, non-finite values, reordered frames — none of them is
ever acted upon), builds the state ``[x, y, θ, v_x, v_y, ω]`` from POSE, TWIST
and the IMU yaw rate, runs policy → observer → filter (the residual is inside
both, and optionally learns online), and sends SET_RPM + SERVO_CMD +
HOST_HEARTBEAT — only for an action the filter certified.

Reactions, all failing safe (brake: SET_CURRENT_BRAKE; e-stop: brake + ESTOP,
latched by default):

* the filter could not certify the action (infeasible QP): brake this period,
  event ``uncertified``;
* stale telemetry — any of POSE/TWIST/IMU older than ``stale_timeout_ms`` by its
  bus time, at the period start or when the command would be sent: e-stop
  (reason ``stale_telemetry``) in that same period;
* a POSE jump beyond what the car can do: e-stop (``pose_jump``, sent as the DBC's
  ``invalid_frame``);
* more missed deadlines within 1 s than ``deadline_budget``: e-stop (``deadline``);
* any frame on the car's ESTOP id, malformed included; an exception in a
  component: e-stop.

With ``latch_estop=False`` a stale-telemetry e-stop clears after
``recover_periods`` periods of fresh telemetry; every other e-stop latches.

Every part is injected — the transport, the clock, the policy, the observer,
the residual, the filter — so the same loop drives a car, an emulator or a
replayed log.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from resdob.core import (
    Clock,
    DisturbanceEstimate,
    FilterResult,
    FloatArray,
    InvalidInputError,
    SafetyContext,
    TimeNs,
)
from resdob.firmware_bridge import (
    CAR_TX,
    CanFrame,
    Codec,
    DriveCommand,
    FrameRejected,
    encode_drive,
    encode_estop,
    encode_host_heartbeat,
)
from resdob.hil.agent import BackgroundResidual
from resdob.hil.harness.config import TELEMETRY, HarnessConfig, Method, NotArmedError
from resdob.hil.harness.recording import StepLog, StepRecord
from resdob.hil.harness.stats import HarnessStats, StepOutcome
from resdob.hil.harness.telemetry import REJECT_POSE_JUMP, TelemetryTracker
from resdob.hil.harness.trainer import ResidualTrainer
from resdob.hil.log import McapRecorder
from resdob.hil.transport import Transport
from resdob.learning import MLPResidual

WIRE_REASON = {"car_estop": "operator", "fault": "fault", "pose_jump": "invalid_frame", "signal": "shutdown"}
"""E-stop reason → the DBC's ESTOP reason value (the others are spelt the same)."""


@dataclass(frozen=True)
class _Control:
    """What the method's part of one period produced."""

    x: FloatArray
    u_nominal: FloatArray
    result: FilterResult | None
    estimate: DisturbanceEstimate | None
    applied: FloatArray
    sent: list[CanFrame]
    mode: str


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
        if transport.is_virtual is not True and not self.config.arm:
            raise NotArmedError(
                f"refusing to start on {transport.name}: it is not a virtual bus and the car would move; "
                "pass --arm (HarnessConfig.arm=True) once the car is on its stand or in a cleared arena"
            )
        self.transport = transport
        self.method = method
        self.clock = clock
        self.recorder = recorder
        self.log = StepLog(recorder)
        self.task = task
        if recorder is not None:
            transport.taps.append(recorder.frame)
        self.codec = Codec(controller_id=self.config.controller_id, accept=CAR_TX)
        self._estop_id = self.codec.bus_id("ESTOP")
        # (extended, id) of every frame the car may send: anything else is counted without decoding
        self._car_ids = frozenset((bool(self.codec.message(n).is_extended_frame), self.codec.bus_id(n)) for n in CAR_TX)
        self.stats = HarnessStats()
        self.telemetry = TelemetryTracker(self.config)
        self._period = self.config.period_ns
        self._stale = self.config.stale_timeout_ns
        self._start: TimeNs | None = None
        self._estop = False
        self._fresh_periods = 0
        self._hb = 0
        self._u_prev: FloatArray | None = None
        self._observer_live = False
        self._fresh_this_step = False
        self._estop_reason = "none"
        self._dob_op: tuple[str, TimeNs] = ("hold", 0)
        self._u_before: FloatArray | None = None
        self._invalid_seen = 0
        self._pose_read_ns: TimeNs = 0
        self._misses: deque[TimeNs] = deque(maxlen=min(self.config.deadline_budget + 1, 10 * int(self.config.rate_hz)))
        self._deadline_trip: str | None = None
        self.trainer = (
            ResidualTrainer(method.residual, self.config.train_every, self.config.train_batch, method.input_lag)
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
        self._shut_down = False

    # --- properties -----------------------------------------------------------------------
    @property
    def estopped(self) -> bool:
        """Whether the harness is in e-stop (braking)."""
        return self._estop

    @property
    def period_ns(self) -> TimeNs:
        """Loop period."""
        return self._period

    def shutdown(self, detail: str = "brake") -> None:
        """Leave the car safe: brake and e-stop once more (end of run, a signal, crash unwinding).

        Then stops the learning workers (an update in flight is finished and swapped in).
        Idempotent: only the first call brakes and logs.

        Args:
            detail: Why, for the log's ``shutdown`` event (``brake``, ``signal SIGTERM``, ...).
        """
        if self._shut_down:
            return
        self._shut_down = True
        try:
            self._brake_on_shutdown(detail)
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

    def _brake_on_shutdown(self, detail: str) -> None:
        if self.transport.closed:
            return
        t = self.clock.now_ns()
        try:
            self._send(self._brake_frames(t, "shutdown"))
        except Exception:  # the bus may be what failed; nothing more can be done from here
            return
        if self.recorder is not None:
            self.recorder.write("/hil/events", t, {"step": self.stats.steps, "kind": "shutdown", "detail": detail})

    def note_missed(self, t_ns: TimeNs, n: int = 1) -> None:
        """Count ``n`` missed deadlines at ``t_ns``; past the budget the next period e-stops (``deadline``)."""
        self.stats.deadline_missed += n
        for _ in range(min(n, self._misses.maxlen or 0)):
            self._misses.append(t_ns)
        while self._misses and t_ns - self._misses[0] >= 1_000_000_000:
            self._misses.popleft()
        if len(self._misses) > self.config.deadline_budget and self._deadline_trip is None:
            self._deadline_trip = (
                f"{len(self._misses)} missed deadlines within 1 s (budget {self.config.deadline_budget})"
            )

    # --- one period -----------------------------------------------------------------------
    def _event(self, t_ns: TimeNs, kind: str, detail: str, events: list[str]) -> None:
        self.log.event(t_ns, self.stats.steps, kind, detail, events)

    def _reject(self, t_ns: TimeNs, reason: str, detail: str, events: list[str], n: int = 1) -> None:
        self.stats.rejected[reason] += n
        self._event(t_ns, f"rejected:{reason}", detail, events)

    def _ingest(self, t_ns: TimeNs, events: list[str]) -> None:
        cap = self.config.max_frames_per_cycle
        frames, dropped, more = self.transport.drain_newest(cap, keep_id=self._estop_id)
        if more:
            self.stats.flood_cycles += 1
            self._event(t_ns, "flood", f"more than {2 * cap} frames waiting", events)
        if dropped:
            self.stats.dropped_frames += dropped
            self._event(t_ns, "dropped", f"{dropped} backlog frames discarded unread", events)
        invalid = self.transport.stats.rx_invalid - self._invalid_seen
        if invalid:
            self._invalid_seen += invalid
            self._reject(t_ns, "bad_id", f"{invalid} frames with an id outside its format", events, invalid)
        unknown = 0
        for frame in frames:
            car_estop = frame.arbitration_id == self._estop_id and not frame.is_extended_id
            if (frame.is_extended_id, frame.arbitration_id) not in self._car_ids:
                unknown += 1  # a babbling node's flood costs a set lookup per frame, not a decode
                continue
            try:
                dec = self.codec.decode(frame)
            except FrameRejected as err:
                self._reject(t_ns, err.reason, str(err), events)
                if car_estop:  # fail safe: a frame on the e-stop id is an e-stop, however mangled
                    self._trip(t_ns, "car_estop", f"malformed ESTOP frame from the car ({err.reason})", events)
                continue
            refused = self.telemetry.offer(dec)
            if refused is not None:
                detail = self.telemetry.last_jump if refused == REJECT_POSE_JUMP else f"older {dec.name} frame"
                self._reject(t_ns, refused, detail or refused, events)
                if refused == REJECT_POSE_JUMP:
                    self._trip(t_ns, "pose_jump", detail or refused, events)
                continue
            self.stats.accepted[dec.name] += 1
            if car_estop:
                self._trip(t_ns, "car_estop", "the car reported an e-stop", events)
            if dec.name == "POSE":
                self._fresh_this_step = True
        if unknown:
            self._reject(t_ns, "unknown_id", f"{unknown} frames on ids the car does not send", events, unknown)
        self.stats.telemetry_gaps = self.telemetry.gaps
        if self._fresh_this_step:
            self._pose_read_ns = self.clock.now_ns()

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
        return self.telemetry.age_ns(t_ns)

    def _send(self, frames: list[CanFrame]) -> list[CanFrame]:
        return [self.transport.send(f) for f in frames]

    def _brake_frames(self, t_ns: TimeNs, reason: str) -> list[CanFrame]:
        cmd = DriveCommand(0.0, 0.0, brake_current_a=self.config.brake_current_a)
        frames = encode_drive(self.codec, cmd, self._hb, t_ns)
        frames.append(
            encode_estop(
                self.codec,
                engaged=True,
                source="host",
                reason=WIRE_REASON.get(reason, reason),
                counter=self._hb,
                t_ns=t_ns,
            )
        )
        frames.append(encode_host_heartbeat(self.codec, self._hb, "estop", t_ns))
        return frames

    def _hold_frames(self, t_ns: TimeNs, mode: str) -> list[CanFrame]:
        """Brake without an e-stop (waiting for telemetry, or an action the filter could not certify)."""
        cmd = DriveCommand(0.0, 0.0, brake_current_a=self.config.brake_current_a)
        frames = encode_drive(self.codec, cmd, self._hb, t_ns)
        frames.append(encode_host_heartbeat(self.codec, self._hb, mode, t_ns))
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
        if self._deadline_trip is not None:
            self._trip(t, "deadline", self._deadline_trip, events)
            self._deadline_trip = None
        self._ingest(t, events)
        age = self.telemetry.age_ns(t)
        if age is not None and t - age < self._start:
            # telemetry from before the loop's first period (the car was up while the host started:
            # a start-up pause must not latch an e-stop): wait for fresh telemetry, as if none had
            # come, within the same stale timeout from the start; never drive on it
            age = None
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

        ctl: _Control | None = None
        if self._estop:
            sent = self._send(self._brake_frames(t, self._estop_reason))
            mode = "estop"
            self.stats.brake_steps += 1
        elif age is None:
            sent = self._send(self._hold_frames(t, "braking"))
            mode = "waiting"
            self.stats.brake_steps += 1
        else:
            try:
                ctl = self._control(t, events)
                sent, mode = ctl.sent, ctl.mode
            except Exception as err:  # a component failed: fail safe, then keep the loop alive
                ctl = None
                self._trip(t, "fault", f"{type(err).__name__}: {err}", events)
                sent = self._send(self._brake_frames(t, "fault"))
                mode = "estop"
                self.stats.brake_steps += 1
        compute = self.clock.now_ns() - t
        latency = None
        if mode == "driving" and sent and self._fresh_this_step:
            # new pose read off the bus → command: what the harness adds (not the age of held data)
            latency = sent[0].t_ns - self._pose_read_ns
            self.stats.latency_ns.append(latency)
        self.stats.compute_ns.append(compute)
        self.stats.compute_cpu_ns.append(time.thread_time_ns() - cpu0)
        missed = compute > self._period
        if missed:
            self.note_missed(t)
        self.log.step(
            StepRecord(
                step=self.stats.steps,
                t_ns=t,
                mode=mode,
                period_ns=self._period,
                compute_ns=compute,
                latency_ns=latency,
                age_ns=age,
                missed=missed,
                x=None if ctl is None else ctl.x,
                u_nominal=None if ctl is None else ctl.u_nominal,
                u_before=self._u_before,
                applied=None if ctl is None else ctl.applied,
                fresh=self._fresh_this_step,
                t_meas_ns=self.telemetry.pose_t_ns if ctl is not None else 0,
                result=None if ctl is None else ctl.result,
                estimate=None if ctl is None else ctl.estimate,
                dob_op=self._dob_op,
                task=self._task_rec if ctl is not None else None,
                state_names=tuple(self.method.model.state_names),
            )
        )
        if self.background_residual is not None:
            self.stats.train_updates = self.background_residual.applied
        elif self.trainer is not None:
            self.stats.train_updates = self.trainer.updates
        self._hb = (self._hb + 1) & 0xFF
        self.stats.steps += 1
        return StepOutcome(
            t,
            mode,
            None if ctl is None else ctl.x,
            None if ctl is None else ctl.u_nominal,
            None if ctl is None else ctl.result,
            tuple(sent),
            tuple(events),
        )

    def _observe(self, t: TimeNs, x: FloatArray, events: list[str]) -> DisturbanceEstimate | None:
        obs = self.method.observer
        if obs is None:
            return None
        if not self._observer_live or self._u_prev is None:
            obs.reset(t, x)
            self._observer_live = True
            est = obs.estimate
            self._dob_op = ("reset", t)
        elif self._fresh_this_step:
            t_meas = self.telemetry.pose_t_ns
            est = obs.update(t_meas, x, self._u_prev)
            self._dob_op = ("update", t_meas)
        else:
            # no new measurement this period: a held state would read as a disturbance
            est = obs.estimate
            self._dob_op = ("hold", t)
        if est.fault is not None:
            self._event(t, "dob_fault", est.fault, events)
        return est

    def _learn(self, t: TimeNs, x: FloatArray) -> None:
        if not (self._fresh_this_step and self.trainer is not None):
            return
        t_meas = self.telemetry.pose_t_ns
        if self.background_residual is None:
            self.trainer.observe(t_meas, x, self._u_prev)
        else:
            batch = self.trainer.collect(t_meas, x, self._u_prev)
            if batch is not None:
                n = self.background_residual.submit(batch)
                self.log.learning(t, self.stats.steps, "residual_submit", {"n": n, "t_meas_ns": t_meas})

    def _control(self, t: TimeNs, events: list[str]) -> _Control:
        m = self.method
        x = self.telemetry.state()
        self._u_before = self._u_prev
        est = self._observe(t, x, events)
        self._learn(t, x)
        if self.task is not None:
            self._task_rec = self.task(t, x)
        if m.agent is not None:
            u_nom = np.asarray(m.agent.control(x, self._task_rec), dtype=np.float64).reshape(-1)
        else:
            u_nom = np.asarray(m.policy.act(m.observation(x, t)), dtype=np.float64).reshape(-1)
        result: FilterResult | None = None
        certified = True
        if m.safety_filter is not None:
            result = m.safety_filter.filter(x, u_nom, SafetyContext(specs=m.specs, t_ns=t, disturbance=est))
            u = np.asarray(result.u, dtype=np.float64)
            if result.fallback is not None:
                self.stats.filter_fallbacks += 1
                self._event(t, "filter_fallback", result.fallback, events)
            if not result.feasible:
                self.stats.infeasible += 1
                certified = False
            elif m.input_lag is not None and not self._fresh_this_step:
                # The lag model's ū advances only with an observer update: on a step without a fresh
                # measurement it is a period behind, and the row for ū⁺ is not the car's (measured:
                # hazard entries at 100 Hz with 50 Hz poses). Fail closed: brake, as for an infeasible QP.
                self.stats.stale_input_model += 1
                certified = False
            if result.intervened:
                self.stats.interventions += 1
        else:
            u = m.model.control_bounds.clip(np.nan_to_num(u_nom, nan=0.0, posinf=0.0, neginf=0.0))
        if not np.all(np.isfinite(u)):
            raise InvalidInputError(f"non-finite action {u} after the filter")
        # the command goes out now: the telemetry it rests on must still be fresh by its bus time
        age_send = self.telemetry.age_ns(self.clock.now_ns())
        if age_send is not None and age_send > self._stale:
            self._trip(t, "stale_telemetry", f"telemetry {age_send / 1e6:.4} ms old when the command was due", events)
            sent, mode, applied = self._send(self._brake_frames(t, "stale_telemetry")), "estop", np.zeros_like(u)
            self.stats.brake_steps += 1
        elif not certified:
            assert result is not None
            self.stats.uncertified += 1
            why = (
                f"filter infeasible (slack {result.slack:.3g})"
                if not result.feasible
                else "no fresh measurement for the lag model's ū"
            )
            self._event(t, "uncertified", f"{why}: braking", events)
            sent, mode, applied = self._send(self._hold_frames(t, "braking")), "braking", np.zeros_like(u)
            self.stats.brake_steps += 1
        else:
            frames = encode_drive(self.codec, m.command(u), self._hb, t)
            frames.append(encode_host_heartbeat(self.codec, self._hb, "running", t))
            sent, mode, applied = self._send(frames), "driving", u
            self.stats.drive_steps += 1
        if m.agent is not None:
            m.agent.applied(applied)
        self._u_prev = applied
        return _Control(x, u_nom, result, est, applied, sent, mode)

    def _poll_learning(self, t: TimeNs) -> None:
        """Swap in finished background updates (between steps: this step sees one set of weights)."""
        k = self.stats.steps
        agent = self.method.agent
        if agent is not None:
            for ev in agent.poll():
                self.log.learning(t, k, ev.kind, ev.data)
            self.stats.policy_updates = agent.updates
            self.stats.multiplier = agent.multiplier
            if agent.error is not None:
                err = agent.error
                agent.error = None
                self.log.learning(t, k, "policy_update_failed", {"detail": f"{type(err).__name__}: {err}"})
        bg = self.background_residual
        if bg is not None:
            swapped = bg.poll()
            if swapped is not None:
                self.log.learning(t, k, "residual_swap", {"n": swapped[0], "loss": swapped[1]})
            if bg.error is not None:
                err, bg.error = bg.error, None
                self.log.learning(t, k, "residual_update_failed", {"detail": f"{type(err).__name__}: {err}"})


__all__ = ["TELEMETRY", "Harness", "HarnessConfig", "Method", "NotArmedError"]
