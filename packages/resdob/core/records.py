"""Records and clocks: one environment step, and injectable time sources.

Timestamps are integer nanoseconds everywhere. Components that need "now" take
a :class:`Clock` so that replay and tests never depend on wall time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from resdob.core.types import FloatArray, InvalidInputError, TimeNs


@dataclass(frozen=True)
class EnvStep:
    """One step of Algorithm 1, as stored for learning and logging.

    Attributes:
        t_ns: Time at the start of the step.
        x: True (or measured) state at ``t_ns``, shape ``(n,)``.
        u_nominal: The policy's action ``u_RL``.
        u: The action actually applied (the filtered one), as the paper stores.
        x_next: State after the step.
        reward: Task reward of the step.
        cost: Safety cost of the step (≥ 0).
        terminated: Episode ended by the task.
        truncated: Episode ended by the time limit.
    """

    t_ns: TimeNs
    x: FloatArray
    u_nominal: FloatArray
    u: FloatArray
    x_next: FloatArray
    reward: float
    cost: float
    terminated: bool = False
    truncated: bool = False


@runtime_checkable
class Clock(Protocol):
    """A monotonic source of integer-nanosecond time."""

    def now_ns(self) -> TimeNs:
        """Current time in ns."""
        ...


@dataclass
class MonotonicClock:
    """The process's monotonic clock (for real runs on the car)."""

    def now_ns(self) -> TimeNs:
        """``time.monotonic_ns()``."""
        return time.monotonic_ns()


@dataclass
class ManualClock:
    """A clock that only moves when told to: for tests, sims and replay.

    Attributes:
        t_ns: Current time; advanced by :meth:`advance` or :meth:`set`.
    """

    t_ns: TimeNs = field(default=0)

    def now_ns(self) -> TimeNs:
        """The stored time."""
        return self.t_ns

    def advance(self, dt_ns: TimeNs) -> TimeNs:
        """Move forward by ``dt_ns`` (≥ 0) and return the new time."""
        if dt_ns < 0:
            raise InvalidInputError(f"ManualClock: cannot go back in time (dt_ns={dt_ns})")
        self.t_ns += int(dt_ns)
        return self.t_ns

    def set(self, t_ns: TimeNs) -> None:
        """Jump to ``t_ns`` (must not be earlier than now)."""
        if t_ns < self.t_ns:
            raise InvalidInputError(f"ManualClock: cannot go back from {self.t_ns} to {t_ns}")
        self.t_ns = int(t_ns)
