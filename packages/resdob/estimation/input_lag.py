"""The actuators' lag in the observer's model (``d`` without the jump at command changes), and per-row bounds.

The robots' actuators do not follow a new command at once, so with the held
command ``u`` as the model's input the lumped disturbance
``d = ẋ − F(x) − G(x)·u`` jumps by ``−G(x)·Δu`` whenever the command changes.
No bound on ``ḋ`` covers that jump, and it is most of the observer's error in
closed loop (docs/VERIFICATION.md §1a). Modelling the lag removes it: the
model's input becomes ``ū``, the command through a first-order lag per control
channel,

    ū' = (u − ū)/τ̂,   so over a hold of length Δt:
    ū(t₀ + Δt) = u + (ū(t₀) − u)·e^{−Δt/τ̂},
    mean of ū over the hold = u + (ū(t₀) − u)·(τ̂/Δt)·(1 − e^{−Δt/τ̂}).

:class:`LaggedInputObserver` wraps any observer: it feeds the inner one the
hold's mean of ``ū`` in place of the held command (the observer integrates
``G(x)·u`` over the interval, so the mean is the input that interval saw) and
reports ``ū`` and ``β = 1 − e^{−T/τ̂}`` with every estimate, so the filter can
write its constraint for the input it actually gets at the end of the next
control period ``T``: ``ū⁺ = ū + β·(u − ū)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from resdob.core import (
    DisturbanceEstimate,
    DisturbanceObserver,
    FloatArray,
    InvalidInputError,
    TimeNs,
    option,
)

__all__ = ["InputLag", "LaggedInputObserver", "RowBoundObserver"]


@dataclass(frozen=True)
class InputLag:
    """A first-order lag per control channel, as the observer and filter model the actuators.

    Attributes:
        tau_s: Time constant per control channel, s (one value: every channel).
        period_s: The control period ``T`` the filter's next command is held for, s.
    """

    tau_s: tuple[float, ...] = option(help="lag time constant τ̂ per control channel, s (one value: all)")
    period_s: float = option(help="control period T, s")

    def __post_init__(self) -> None:
        if not self.tau_s or not all(
            isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) and t > 0 for t in self.tau_s
        ):
            raise InvalidInputError(f"InputLag: tau_s must be finite and > 0 per channel, got {self.tau_s!r}")
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise InvalidInputError(f"InputLag: period_s must be finite and > 0, got {self.period_s!r}")

    def taus(self, control_dim: int) -> FloatArray:
        """``τ̂`` as a ``(m,)`` array.

        Raises:
            InvalidInputError: Neither one value nor one per channel.
        """
        if len(self.tau_s) not in (1, control_dim):
            raise InvalidInputError(
                f"InputLag: tau_s needs 1 or {control_dim} values (one per control channel), got {len(self.tau_s)}"
            )
        return np.broadcast_to(np.asarray(self.tau_s, dtype=np.float64), (control_dim,)).copy()

    def gain(self, control_dim: int) -> FloatArray:
        """``β = 1 − e^{−T/τ̂}``, ``(m,)``: how far ``ū`` moves towards a new command in one period."""
        return -np.expm1(-self.period_s / self.taus(control_dim))

    def advance(self, u_bar: FloatArray, u: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
        """``(mean of ū over the hold, ū at its end)`` for command ``u`` held ``dt_s`` from ``u_bar``.

        The mean is the input the interval saw (what the observer integrates and the
        residual learns from); the end is where the next hold starts.
        """
        tau = self.taus(np.shape(u)[-1])
        decay = np.exp(-dt_s / tau)
        start = np.asarray(u_bar, dtype=np.float64)
        ua = np.asarray(u, dtype=np.float64)
        return ua + (start - ua) * (tau / dt_s) * (1.0 - decay), ua + (start - ua) * decay


class LaggedInputObserver:
    """An observer whose model input is the lagged command ``ū`` (a :class:`~resdob.core.DisturbanceObserver`).

    ``ū`` starts at 0 on every (re)start of an environment, the zero command the
    robots stand still under. An environment whose command or state was not finite
    restarts ``ū`` at 0 too, as the inner observer restarts its estimate.

    Args:
        inner: The observer that estimates ``d`` (its model, residual and bound unchanged).
        lag: The lag per control channel and the control period.
        control_dim: Number of control channels ``m``.
    """

    def __init__(self, inner: DisturbanceObserver, lag: InputLag, control_dim: int) -> None:
        if control_dim < 1:
            raise InvalidInputError(f"LaggedInputObserver: control_dim must be ≥ 1, got {control_dim}")
        self.inner = inner
        self.lag = lag
        self._m = control_dim
        self._beta = lag.gain(control_dim)
        self._beta.setflags(write=False)
        self._u_bar: FloatArray | None = None
        self._t: int | None = None

    @property
    def input_state(self) -> FloatArray | None:
        """``ū`` now (``(m,)`` or ``(N, m)``); ``None`` before the first reset or update."""
        return None if self._u_bar is None else self._u_bar.copy()

    @property
    def estimate(self) -> DisturbanceEstimate:
        """The inner estimate with ``ū`` and ``β`` attached (see :class:`~resdob.core.DisturbanceEstimate`)."""
        return self._attach(self.inner.estimate)

    def reset(self, t_ns: TimeNs, x: FloatArray, *, envs: Sequence[bool] | np.ndarray | None = None) -> None:
        """Restart the inner observer and ``ū = 0`` (for ``envs`` only, when given)."""
        self.inner.reset(t_ns, x, envs=envs)
        xa = np.asarray(x, dtype=np.float64)
        shape = (self._m,) if xa.ndim == 1 else (xa.shape[0], self._m)
        if envs is None or self._u_bar is None or self._u_bar.shape != shape:
            self._u_bar = np.zeros(shape)
        else:
            self._u_bar[np.asarray(envs, dtype=bool)] = 0.0
        self._t = int(t_ns)

    def update(self, t_ns: TimeNs, x: FloatArray, u: FloatArray) -> DisturbanceEstimate:
        """Advance ``ū`` over the hold since the last call and update the inner observer with its mean."""
        ua = np.asarray(u, dtype=np.float64)
        t = int(t_ns) if isinstance(t_ns, (int, np.integer)) and not isinstance(t_ns, bool) else None
        if self._u_bar is None or self._t is None or t is None or ua.shape != self._u_bar.shape:
            # no hold to integrate over (first call, or an input the inner observer will reject):
            # the inner observer decides, and ū restarts at 0
            est = self.inner.update(t_ns, x, u)
            xa = np.asarray(x)
            self._u_bar = np.zeros((self._m,) if xa.ndim == 1 else (xa.shape[0], self._m))
            self._t = t
            return self._attach(est)
        dt = (t - self._t) * 1e-9
        if dt <= 0:  # the inner observer applies its timestamp policy; ū stays where it was
            return self._attach(self.inner.update(t_ns, x, u))
        fed, end = self.lag.advance(self._u_bar, ua, dt)
        est = self.inner.update(t_ns, x, fed)
        bad = ~np.isfinite(end)
        if bad.any():
            end = np.where(bad.any(axis=-1, keepdims=True), 0.0, end)
        if est.fault is not None:
            if est.faulted is None or end.ndim == 1:
                end = np.zeros_like(end)
            else:
                end = np.where(np.asarray(est.faulted, dtype=bool)[:, None], 0.0, end)
        self._u_bar = end
        self._t = t
        return self._attach(est)

    def _attach(self, est: DisturbanceEstimate) -> DisturbanceEstimate:
        if self._u_bar is None:
            return est
        return dataclasses.replace(est, input_state=self._u_bar.copy(), input_gain=self._beta)


class RowBoundObserver:
    """An observer that also reports a bound on ``|d̂_i − d_i|`` per state row (a core ``DisturbanceObserver``).

    ``‖∂ψ/∂x‖₂·γ`` with a Euclidean ``γ`` pays for an error on any row at the
    gradient's full length; with the error bounded row by row the filter can
    subtract ``Σ_i |∂ψ/∂x_i|·γ_i`` instead (Hölder's inequality), which is far
    smaller when, as on these robots, the error sits on the speed row while the
    gradient is longest on the position rows. The bounds are reported only where
    the inner estimate is converged (finite ``bound``); elsewhere the filter keeps
    the inner bound's fail-safe reading.

    Args:
        inner: The observer whose estimate gets the bounds.
        row_bound: ``γ_i`` per state row, ``(n,)``: 0 on the rows the observer holds at 0.
    """

    def __init__(self, inner: DisturbanceObserver, row_bound: Sequence[float] | FloatArray) -> None:
        rb = np.array(row_bound, dtype=np.float64)
        if rb.ndim != 1 or not rb.size or not np.all(np.isfinite(rb)) or np.any(rb < 0):
            raise InvalidInputError(f"RowBoundObserver: row_bound must be finite and ≥ 0 per row, got {row_bound!r}")
        rb.setflags(write=False)
        self.inner = inner
        self.row_bound = rb

    @property
    def estimate(self) -> DisturbanceEstimate:
        """The inner estimate with ``row_bound`` attached."""
        return self._attach(self.inner.estimate)

    def reset(self, t_ns: TimeNs, x: FloatArray, *, envs: Sequence[bool] | np.ndarray | None = None) -> None:
        """Restart the inner observer."""
        self.inner.reset(t_ns, x, envs=envs)

    def update(self, t_ns: TimeNs, x: FloatArray, u: FloatArray) -> DisturbanceEstimate:
        """Update the inner observer; its estimate with ``row_bound`` attached."""
        return self._attach(self.inner.update(t_ns, x, u))

    def _attach(self, est: DisturbanceEstimate) -> DisturbanceEstimate:
        if np.shape(est.d_hat)[-1] != self.row_bound.size:
            raise InvalidInputError(
                f"RowBoundObserver: {self.row_bound.size} row bounds for a {np.shape(est.d_hat)[-1]}-state estimate"
            )
        return dataclasses.replace(est, row_bound=self.row_bound)
