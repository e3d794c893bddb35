"""Safety-set specifications, the filter interface and its diagnostics.

Specs are plain geometry in the world frame ``W`` (metres, m/s): a sim, a CAN
telemetry decoder or a log replayer can produce them without knowing anything
about barrier functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar, runtime_checkable

import numpy as np

from resdob.core.estimation import DisturbanceEstimate
from resdob.core.types import AnyArray, FloatArray, InvalidInputError, TimeNs


def _finite_pair(owner: str, name: str, value: tuple[float, float]) -> None:
    if len(value) != 2 or not all(math.isfinite(float(v)) for v in value):
        raise InvalidInputError(f"{owner}: {name} must be two finite numbers, got {value!r}")


@dataclass(frozen=True)
class Circle:
    """A static disc to stay out of: hazard, pillar, vase.

    Attributes:
        center: ``p_WO`` in metres.
        radius: Disc radius in metres (> 0). The robot's own radius is added by
            the filter, not here.
    """

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        _finite_pair("Circle", "center", self.center)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise InvalidInputError(f"Circle: radius must be finite and > 0, got {self.radius}")


@dataclass(frozen=True)
class MovingCircle:
    """A disc moving at constant velocity over the filter's horizon (gremlins, cars).

    Attributes:
        center: ``p_WO`` at the context's time, metres.
        velocity: ``v_WO`` in m/s, assumed constant (the paper's assumption).
        radius: Disc radius in metres (> 0).
    """

    center: tuple[float, float]
    velocity: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        _finite_pair("MovingCircle", "center", self.center)
        _finite_pair("MovingCircle", "velocity", self.velocity)
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise InvalidInputError(f"MovingCircle: radius must be finite and > 0, got {self.radius}")


@dataclass(frozen=True)
class HalfPlane:
    """A wall: the safe side is ``normal · p_W ≥ offset``.

    Attributes:
        normal: Unit normal pointing into the safe side (normalised on creation
            is *not* done: a non-unit normal is rejected so offsets stay metres).
        offset: Signed distance of the wall from the origin along ``normal``, m.
    """

    normal: tuple[float, float]
    offset: float

    def __post_init__(self) -> None:
        _finite_pair("HalfPlane", "normal", self.normal)
        if abs(math.hypot(*self.normal) - 1.0) > 1e-9 or not math.isfinite(self.offset):
            raise InvalidInputError(f"HalfPlane: need a unit normal and finite offset, got {self}")


SafetySpec = Circle | MovingCircle | HalfPlane
"""Any one safety-set specification."""


@dataclass(frozen=True)
class SafetyContext:
    """Everything the filter needs about the world at one step, besides the state.

    Attributes:
        specs: The safety sets to respect this step, in a stable order (barrier
            values and active-constraint indices refer to this order).
        t_ns: Time of the step, integer ns.
        disturbance: Latest observer output, or ``None`` for methods without DOB.
    """

    specs: tuple[SafetySpec, ...] = ()
    t_ns: TimeNs = 0
    disturbance: DisturbanceEstimate | None = None


@dataclass(frozen=True, slots=True)
class FilterResult:
    """What one call of a safety filter decided, and why.

    Attributes:
        u: Safe action, shape ``(m,)``; always finite and inside the control bounds.
        u_nominal: The action that was asked for.
        feasible: True when every barrier constraint holds at ``u`` without slack.
        slack: Largest constraint relaxation used (0 when feasible), in the
            constraint's units.
        active: Indices (into ``context.specs``) of constraints active at ``u``.
        barriers: ``h_i(x)`` for every spec, shape ``(len(specs),)``.
        iterations: Solver iterations (0 for closed-form paths).
        solve_time_s: Wall time spent building and solving, seconds.
        solver: Which path solved it ("osqp", "exact", "none", "fallback").
        fallback: ``None``, or why the backup action was returned (e.g. NaN input).
    """

    u: FloatArray
    u_nominal: FloatArray
    feasible: bool
    slack: float
    active: tuple[int, ...]
    barriers: FloatArray
    iterations: int
    solve_time_s: float
    solver: str
    fallback: str | None = None
    extras: dict[str, float] = field(default_factory=dict)

    @property
    def intervention(self) -> float:
        """``‖u − u_nominal‖₂``: how much the filter changed the action."""
        return float(np.linalg.norm(np.asarray(self.u) - np.asarray(self.u_nominal)))

    @property
    def intervened(self) -> bool:
        """True when the filter changed the action by more than 1e-9."""
        return self.intervention > 1e-9


@runtime_checkable
class SafetyFilter(Protocol):
    """Maps a nominal action to a safe one, reporting its diagnostics."""

    def filter(self, x: FloatArray, u_nominal: FloatArray, context: SafetyContext) -> FilterResult:
        """Return the safe action for state ``x`` (``(n,)``) and ``u_nominal`` (``(m,)``).

        Must never raise on non-finite input; it returns the documented backup
        action with ``fallback`` set instead.
        """
        ...


class BatchFilterOutcome(Protocol):
    """What one :meth:`BatchSafetyFilter.filter_batch` call decided for ``N`` environments.

    Read-only arrays with a leading environment axis, so a training loop counts
    interventions and infeasible steps without a Python loop.
    """

    @property
    def u(self) -> FloatArray:
        """Safe actions ``(N, m)``, finite and inside the control bounds."""
        ...

    @property
    def feasible(self) -> AnyArray:
        """``(N,)`` booleans: every constraint held without slack."""
        ...

    @property
    def barriers(self) -> FloatArray:
        """``h_i(x)`` per environment and spec, ``(N, K)``."""
        ...

    @property
    def fallback(self) -> AnyArray:
        """``(N,)`` booleans: the backup action was returned."""
        ...

    @property
    def intervention(self) -> FloatArray:
        """``‖u − u_nominal‖₂`` per environment, ``(N,)``."""
        ...

    def result(self, i: int) -> FilterResult:
        """Environment ``i`` as a :class:`FilterResult`."""
        ...


PackedSpecs = TypeVar("PackedSpecs", contravariant=True)
"""The filter's own packed form of ``N`` spec sets (``resdob.safety.SpecBatch`` for ``CBFFilter``)."""


@runtime_checkable
class BatchSafetyFilter(SafetyFilter, Protocol[PackedSpecs]):
    """A :class:`SafetyFilter` that also filters ``N`` environments in one call.

    What the training loop and log replay call once per vector step. The specs
    come either as one :class:`SafetyContext` per environment or, on the hot
    path, already packed by the caller (packing once per episode instead of once
    per step); the packed type is the filter's own, hence the type parameter.
    """

    def filter_batch(
        self,
        x: FloatArray,
        u_nominal: FloatArray,
        specs: PackedSpecs | Sequence[SafetyContext],
        disturbance: DisturbanceEstimate | None = None,
    ) -> BatchFilterOutcome:
        """Safe actions for states ``(N, n)`` and nominal actions ``(N, m)``; the same
        results as ``N`` calls of :meth:`filter`.

        ``disturbance`` is the batched estimate (``d_hat (N, n)``, bound scalar or
        ``(N,)``); ``None`` with contexts uses each context's own estimate.
        """
        ...


AnyBatchSafetyFilter = BatchSafetyFilter[Any]
"""A batch filter whose packed-spec type the caller does not use (it passes contexts)."""
