"""What a harness run counts (:class:`HarnessStats`) and what one period did (:class:`StepOutcome`)."""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from resdob.core import FilterResult, FloatArray, TimeNs
from resdob.firmware_bridge import CanFrame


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
    uncertified: int = 0
    """Periods the filter could not certify (infeasible QP, or a stale lag model): braked instead of
    sending its action."""
    stale_input_model: int = 0
    """Of those, periods without a fresh measurement while the observer models the actuators' lag."""
    dropped_frames: int = 0
    """Frames of a backlog discarded unread (the newest ``max_frames_per_cycle`` were handled)."""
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
            "stale_input_model": self.stale_input_model,
            "infeasible": self.infeasible,
            "uncertified": self.uncertified,
            "dropped_frames": self.dropped_frames,
            "train_updates": self.train_updates,
            "policy_updates": self.policy_updates,
            "multiplier": self.multiplier,
            "estop_reason": self.estop_reason,
            "compute_p50_us": _pct_us(self.compute_ns, 50),
            "compute_p99_us": _pct_us(self.compute_ns, 99),
            "compute_p999_us": _pct_us(self.compute_ns, 99.9),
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
        mode: ``waiting`` (no telemetry yet), ``driving``, ``braking`` (the filter could not
            certify an action: braked for this period) or ``estop``.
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
