"""Records and clocks: one environment step, and injectable time sources.

Timestamps are integer nanoseconds everywhere. Components that need "now" take
a :class:`Clock` so that replay and tests never depend on wall time.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from resdob.core.safety import SafetyContext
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


_STATE, _CONTEXT, _DISTURBANCE, _COST = "state", "safety_context", "disturbance", "cost"


@dataclass(frozen=True)
class SafetyStep:
    """What a simulated environment hands the safety stack after each reset and step.

    Gymnasium's ``info`` is a string-keyed dict (the documented keys stay for
    users of the envs); the training loop reads it only through
    :meth:`from_info`, and the sims write it only through :meth:`to_info`, so the
    keys are spelled here once and their types checked at the boundary.

    Attributes:
        state: True state ``x``, shape ``(n,)``.
        context: The step's safety sets (world frame) and time.
        cost: Safety cost of the step (≥ 0; 0 after a reset).
        disturbance: The true lumped disturbance ``d`` in state-derivative units,
            shape ``(n,)``, where the sim knows it (for the DOB-error metric); else ``None``.
    """

    state: FloatArray
    context: SafetyContext = field(default_factory=SafetyContext)
    cost: float = 0.0
    disturbance: FloatArray | None = None

    def to_info(self) -> dict[str, Any]:
        """The record as ``info`` entries (``state``, ``safety_context``, ``disturbance``, ``cost``)."""
        return {_COST: float(self.cost), _STATE: self.state, _DISTURBANCE: self.disturbance, _CONTEXT: self.context}

    @classmethod
    def from_info(cls, info: Mapping[str, Any]) -> SafetyStep:
        """Read the record back from an env's ``info``.

        A missing or wrongly shaped ``disturbance`` reads as ``None`` (that sim does
        not know it); a missing context as no safety sets; a missing cost as 0.

        Raises:
            InvalidInputError: No ``state``, a state that is not one vector, or a
                ``safety_context`` that is not a :class:`SafetyContext`.
        """
        if _STATE not in info:
            raise InvalidInputError("env info has no 'state': not a resdob environment?")
        x = np.asarray(info[_STATE], dtype=np.float64)
        if x.ndim != 1:
            raise InvalidInputError(f"env info: state must be one vector, got shape {x.shape}")
        ctx = info.get(_CONTEXT)
        if ctx is None:
            ctx = SafetyContext()
        elif not isinstance(ctx, SafetyContext):
            raise InvalidInputError(f"env info: safety_context must be a SafetyContext, got {type(ctx).__name__}")
        d = info.get(_DISTURBANCE)
        d_arr = None if d is None else np.asarray(d, dtype=np.float64).reshape(-1)
        return cls(
            state=x,
            context=ctx,
            cost=float(info.get(_COST, 0.0)),
            disturbance=d_arr if d_arr is not None and d_arr.shape == x.shape else None,
        )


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
