"""What the harness writes to its MCAP log each period (the topics of :data:`resdob.hil.log.SCHEMAS`).

One place knows which topics a control step produces, so the replayer's
cross-check (every driving step has its state, actions, barriers and DOB
records) and the writer cannot drift apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from resdob.core import DisturbanceEstimate, FilterResult, FloatArray, TimeNs
from resdob.hil.harness.config import MAX_EVENTS_PER_STEP
from resdob.hil.log import McapRecorder

CONTROL_MODES = ("driving", "braking")
"""Timing modes of a period that ran the method: it logs a full step (state, actions, ...)."""


@dataclass(frozen=True)
class StepRecord:
    """Everything one period logs besides its events.

    Attributes:
        step: Period index.
        t_ns: Period start.
        mode: The period's mode (see :class:`~resdob.hil.harness.stats.StepOutcome`).
        period_ns: Loop period.
        compute_ns: Time the period computed for.
        latency_ns: New POSE read off the bus → first command sent (``None`` unless a fresh pose was used).
        age_ns: Telemetry age at the period start.
        missed: Whether the period overran.
        x: State used (``None`` when the method did not run).
        u_nominal: Policy action.
        u_before: The control applied before this period (what the observer was fed).
        applied: The control applied this period (zeros when it braked).
        fresh: Whether the state came from a new POSE.
        t_meas_ns: The newest POSE's time.
        result: Filter result, or ``None`` without a filter.
        estimate: DOB estimate, or ``None`` without an observer.
        dob_op: The observer operation and its time (``reset``/``update``/``hold``).
        task: The task hook's record.
        state_names: Names of the state's entries.
    """

    step: int
    t_ns: TimeNs
    mode: str
    period_ns: TimeNs
    compute_ns: TimeNs
    latency_ns: TimeNs | None
    age_ns: TimeNs | None
    missed: bool
    x: FloatArray | None = None
    u_nominal: FloatArray | None = None
    u_before: FloatArray | None = None
    applied: FloatArray | None = None
    fresh: bool = False
    t_meas_ns: TimeNs = 0
    result: FilterResult | None = None
    estimate: DisturbanceEstimate | None = None
    dob_op: tuple[str, TimeNs] = ("hold", 0)
    task: dict[str, Any] | None = None
    state_names: tuple[str, ...] = ()


class StepLog:
    """The harness's writer: events, learning records and one :class:`StepRecord` per period.

    With no recorder every call is a no-op, so the control loop never branches on it.
    """

    def __init__(self, recorder: McapRecorder | None) -> None:
        self.recorder = recorder

    def event(self, t_ns: TimeNs, step: int, kind: str, detail: str, events: list[str]) -> None:
        """Note event ``kind`` in ``events``; log it unless this period already logged enough of that kind."""
        events.append(kind)
        if self.recorder is not None and events.count(kind) <= MAX_EVENTS_PER_STEP:
            self.recorder.write("/hil/events", t_ns, {"step": step, "kind": kind, "detail": detail})

    def learning(self, t_ns: TimeNs, step: int, kind: str, data: dict[str, Any]) -> None:
        """An on-car learning record (update swapped in, batch submitted, failure)."""
        if self.recorder is not None:
            self.recorder.write("/hil/learning", t_ns, {"step": step, "kind": kind, **data})

    def step(self, r: StepRecord) -> None:
        """Log one period: its timing, and when the method ran, its inputs and outputs."""
        rec = self.recorder
        if rec is None:
            return
        k, t = r.step, r.t_ns
        rec.write(
            "/hil/timing",
            t,
            {
                "step": k,
                "mode": r.mode,
                "period_ns": r.period_ns,
                "compute_ns": r.compute_ns,
                "latency_ns": r.latency_ns,
                "telemetry_age_ns": r.age_ns,
                "deadline_missed": r.missed,
            },
        )
        if r.x is None or r.u_nominal is None:
            return
        rec.write(
            "/hil/state",
            t,
            {
                "step": k,
                "x": r.x,
                "fresh": r.fresh,
                "t_meas_ns": r.t_meas_ns,
                "u_prev": r.u_before,
                "names": list(r.state_names),
            },
        )
        rec.write("/hil/policy_action", t, {"step": k, "u": r.u_nominal})
        applied = r.applied if r.applied is not None else r.u_nominal
        res = r.result
        if res is not None:
            rec.write(
                "/hil/filtered_action",
                t,
                {
                    "step": k,
                    "u": res.u,
                    "applied": applied,
                    "feasible": res.feasible,
                    "slack": res.slack,
                    "solver": res.solver,
                    "fallback": res.fallback,
                    "intervention": res.intervention,
                    "intervened": res.intervened,
                },
            )
            h = np.asarray(res.barriers, dtype=float)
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
        if r.estimate is not None:
            op, t_op = r.dob_op
            est = r.estimate
            rec.write(
                "/hil/dob",
                t,
                {"step": k, "op": op, "t_op_ns": t_op, "d_hat": est.d_hat, "bound": est.bound, "fault": est.fault},
            )
        if r.task is not None:
            rec.write("/hil/task", t, {"step": k, **r.task})
