"""Interfaces for disturbance estimation and residual model learning.

The residual model and the disturbance observer meet the safety filter here:
the filter asks the residual for ``Δf, Δg`` and the observer for ``d̂`` and its
error bound ``γ``, and never knows how either was obtained.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from resdob.core.types import BoolArray, FloatArray, InvalidInputError, TimeNs


@dataclass(frozen=True, slots=True)
class DisturbanceEstimate:
    """One output of a disturbance observer.

    Attributes:
        t_ns: Time of the estimate (integer ns, the observer's clock).
        d_hat: Estimated lumped disturbance in state-derivative units, shape
            ``(n,)`` or ``(N, n)`` for a batch.
        bound: Guaranteed bound ``γ`` on ``‖d̂ − d‖₂`` (same units); a float, or
            shape ``(N,)`` for a batch. ``inf`` when no assumptions are declared
            or the observer has not converged yet (``t < T``).
        fault: ``None`` when healthy; otherwise a short reason (e.g. "non-finite
            input") after which the observer reset itself. Consumers must treat
            a faulted estimate as ``d̂ = 0`` with ``bound = inf``.
        faulted: For a batch only: boolean mask of shape ``(N,)`` saying which
            environments the ``fault`` applies to (those were reset; their rows
            of ``d_hat`` are 0 and of ``bound`` inf). ``None`` means the fault,
            if any, applies to every environment — so a consumer that ignores
            the mask still fails safe.
        input_state: ``ū`` at ``t_ns``, shape ``(m,)`` or ``(N, m)``: the model's input when the
            observer models the actuators' lag (``d = ẋ − F(x) − G(x)·ū``, ``ū`` the command
            through a first-order lag), so ``d`` does not jump when the command does.
            ``None``: the model's input is the held command itself.
        input_gain: ``β``, shape ``(m,)``, with ``input_state``: the fraction of the way
            from ``ū`` to a new command that ``ū`` moves over the next control period,
            so that a filter can state its constraint at the end of that period
            (``ū⁺ = ū + β·(u − ū)``).
        row_bound: Bounds ``γ_i`` on ``|d̂_i − d_i|`` per state row, ``(n,)`` or ``(N, n)``
            (0 on rows the observer holds at 0), valid where ``bound`` is finite. With it a
            filter may subtract ``Σ_i |∂ψ/∂x_i|·γ_i`` (Hölder) instead of ``‖∂ψ/∂x‖₂·γ``:
            far less when the error sits on one row. ``None``: only the Euclidean ``bound``.
    """

    t_ns: TimeNs
    d_hat: FloatArray
    bound: float | FloatArray
    fault: str | None = None
    faulted: BoolArray | None = None
    input_state: FloatArray | None = None
    input_gain: FloatArray | None = None
    row_bound: FloatArray | None = None

    @property
    def healthy(self) -> bool:
        """True when no fault was reported."""
        return self.fault is None

    def fault_of(self, i: int) -> str | None:
        """The fault that applies to environment ``i`` of a batch (``None``: it is healthy)."""
        if self.fault is None or (self.faulted is not None and not bool(self.faulted[i])):
            return None
        return self.fault


@runtime_checkable
class DisturbanceObserver(Protocol):
    """A disturbance observer running on integer-ns timestamps."""

    def reset(self, t_ns: TimeNs, x: FloatArray, *, envs: Sequence[bool] | np.ndarray | None = None) -> None:
        """Restart at time ``t_ns`` from measured state ``x`` with ``d̂ = 0``.

        For a batch, ``envs`` (an ``(N,)`` mask) restarts only those environments
        (episodes end at different steps); ``None`` restarts all of them.
        """
        ...

    def update(self, t_ns: TimeNs, x: FloatArray, u: FloatArray) -> DisturbanceEstimate:
        """Take measured state ``x`` at ``t_ns`` and the control ``u`` applied since
        the previous update; return the estimate valid from ``t_ns``."""
        ...

    @property
    def estimate(self) -> DisturbanceEstimate:
        """The latest estimate (``d̂ = 0``, ``bound = inf`` before any update)."""
        ...


@dataclass(frozen=True)
class TransitionBatch:
    """Transitions for residual learning, all float64.

    Attributes:
        x: States at the start of each transition, shape ``(B, n)``.
        u: Controls applied over the transition, shape ``(B, m)``.
        x_next: States at the end, shape ``(B, n)``.
        dt_s: Duration of each transition in seconds, shape ``(B,)``, all > 0.
    """

    x: FloatArray
    u: FloatArray
    x_next: FloatArray
    dt_s: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        x, u, xn, dt = (np.asarray(a, dtype=np.float64) for a in (self.x, self.u, self.x_next, self.dt_s))
        if x.ndim != 2 or xn.shape != x.shape or u.ndim != 2 or u.shape[0] != x.shape[0]:
            raise InvalidInputError(
                f"TransitionBatch: need x, x_next (B, n) and u (B, m); got {x.shape}, {xn.shape}, {u.shape}"
            )
        if dt.shape != (x.shape[0],) or not np.all(dt > 0):
            raise InvalidInputError(f"TransitionBatch: dt_s must be (B,) and positive, got {dt}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(xn))):
            raise InvalidInputError("TransitionBatch: non-finite values")

    def __len__(self) -> int:
        return int(np.asarray(self.x).shape[0])


@runtime_checkable
class ResidualModel(Protocol):
    """A learnt correction ``Δf(x) + Δg(x)·u`` to a nominal model."""

    def delta_f(self, x: FloatArray) -> FloatArray:
        """Drift residual, shape ``(n,)`` or ``(N, n)``."""
        ...

    def delta_g(self, x: FloatArray) -> FloatArray:
        """Input-matrix residual, shape ``(n, m)`` or ``(N, n, m)``."""
        ...

    def update(self, batch: TransitionBatch) -> float:
        """One online learning step on ``batch``; returns the training loss."""
        ...


@runtime_checkable
class ResidualJacobian(Protocol):
    """Optional extra of a :class:`ResidualModel`: the analytic Jacobian of ``Δf``.

    A high-order CBF differentiates the drift; a residual that offers this is
    differentiated exactly, one that does not is frozen at the current state.
    """

    def jac_delta_f(self, x: FloatArray) -> FloatArray:
        """``∂Δf/∂x``, shape ``(n, n)`` or ``(N, n, n)``."""
        ...


@dataclass(frozen=True)
class ZeroResidual:
    """The residual of a method without residual learning: always zero."""

    state_dim: int
    control_dim: int

    def delta_f(self, x: FloatArray) -> FloatArray:
        """Zeros shaped like ``x``."""
        return np.zeros(np.shape(x), dtype=np.float64)

    def delta_g(self, x: FloatArray) -> FloatArray:
        """Zeros of shape ``(..., n, m)``."""
        return np.zeros((*np.shape(x), self.control_dim), dtype=np.float64)

    def update(self, batch: TransitionBatch) -> float:
        """Nothing to learn."""
        return 0.0
