"""Declared disturbance assumptions and the observer's guaranteed error bound γ(T).

The bound is the one of the DOB-CBF baseline (Cheng et al. 2022; see
docs/ESTIMATION.md §2 for the derivation this package follows). It holds for
``t ≥ T`` when the lumped disturbance ``d(t, x)`` left after the nominal model
and the residual satisfies

    ‖d(t, x) − d(τ, y)‖ ≤ l_t·|t − τ| + l_d·‖x − y‖,     ‖d(t, 0)‖ ≤ b_d,

on a compact state set on which ``‖d‖ ≤ θ`` and ``‖ẋ‖ ≤ φ``; then
``‖ḋ‖ ≤ η = l_t + l_d·φ`` along trajectories, and per channel ``j``

    |d̂_j(t) − d_j(t)| ≤ η·L + (1 − e^{−a_j T})·θ,

where ``L`` is the longest time between a sample the estimate was built from
and the moment it is used (``L = 2T`` for the continuous-time law). With equal
gains this is the familiar ``γ(T) = √n·(2ηT + (1 − e^{−aT})·θ)``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from resdob.core import FloatArray, InvalidInputError, option


def _nonneg(owner: str, name: str, value: float | None, *, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise InvalidInputError(f"{owner}: {name} must be a finite number ≥ 0, got {value!r}")


@dataclass(frozen=True)
class DisturbanceAssumptions:
    """What is declared about the lumped disturbance ``d(t, x)`` (SI units).

    ``d`` is in state-derivative units (m/s² for a velocity row, rad/s for a yaw
    row, ...). ``θ`` is either given (``theta``) or derived as
    ``b_d + l_d·state_radius``; ``φ`` must be given whenever ``l_d > 0``.

    Attributes:
        l_t: Lipschitz constant of ``d`` in time, units of ``d`` per second.
        l_d: Lipschitz constant of ``d`` in the state (1/s for velocity rows).
        b_d: Bound on ``‖d(t, 0)‖`` for every ``t`` (read as "for all t" so that
            ``θ = b_d + l_d·r`` really bounds ``‖d‖`` on ``‖x‖ ≤ r``).
        state_radius: ``r``: the compact state set is ``‖x‖₂ ≤ r``; used only to
            derive ``θ`` when ``theta`` is not given.
        theta: Explicit bound ``θ`` on ``‖d‖₂`` over the state set (overrides
            the derived one).
        phi: Bound ``φ`` on ``‖ẋ‖₂`` over the state set.
        gamma: A bound on ``‖d̂ − d‖`` established elsewhere (e.g. the held-input
            class that ``resdob.verification.disturbance_class`` derives for the
            running system), used instead of ``γ(2T)`` from ``θ`` and ``η``. An
            estimate used later than the steady lag ``2T`` (missed samples) still
            gets the declared class's growth on top: ``gamma + γ(L) − γ(2T)``.
    """

    l_t: float = option(help="Lipschitz constant of d in time (units of d per second).")
    l_d: float = option(0.0, help="Lipschitz constant of d in the state.")
    b_d: float = option(0.0, help="Bound on ||d(t, 0)|| for all t.")
    state_radius: float | None = option(None, help="Radius r of the state set ||x|| <= r (derives theta).")
    theta: float | None = option(None, help="Explicit bound on ||d|| over the state set (overrides b_d + l_d*r).")
    phi: float | None = option(None, help="Bound on ||x_dot|| over the state set (needed when l_d > 0).")
    gamma: float | None = option(None, help="Bound on ||d_hat - d|| established elsewhere (replaces gamma(2T)).")

    def __post_init__(self) -> None:
        owner = "DisturbanceAssumptions"
        _nonneg(owner, "l_t", self.l_t)
        _nonneg(owner, "l_d", self.l_d)
        _nonneg(owner, "b_d", self.b_d)
        _nonneg(owner, "state_radius", self.state_radius, allow_none=True)
        _nonneg(owner, "theta", self.theta, allow_none=True)
        _nonneg(owner, "phi", self.phi, allow_none=True)
        _nonneg(owner, "gamma", self.gamma, allow_none=True)
        if self.l_d > 0 and self.phi is None:
            raise InvalidInputError(f"{owner}: l_d > 0 needs phi (a bound on ||x_dot||) to bound ||d_dot||")
        if self.l_d > 0 and self.theta is None and self.state_radius is None:
            raise InvalidInputError(f"{owner}: l_d > 0 needs theta or state_radius to bound ||d||")

    @property
    def theta_bound(self) -> float:
        """``θ``: the bound on ``‖d‖`` used by γ (explicit, else ``b_d + l_d·r``)."""
        if self.theta is not None:
            return float(self.theta)
        r = 0.0 if self.state_radius is None else float(self.state_radius)
        return float(self.b_d + self.l_d * r)

    @property
    def eta(self) -> float:
        """``η = l_t + l_d·φ``: the bound on ``‖ḋ‖`` along trajectories."""
        phi = 0.0 if self.phi is None else float(self.phi)
        return float(self.l_t + self.l_d * phi)

    def scaled(self, factor: float) -> DisturbanceAssumptions:
        """Every constant multiplied by ``factor`` (for sensitivity studies and tests)."""
        _nonneg("DisturbanceAssumptions.scaled", "factor", factor)

        def s(v: float | None) -> float | None:
            return None if v is None else v * factor

        return DisturbanceAssumptions(
            l_t=self.l_t * factor,
            l_d=self.l_d * factor,
            b_d=self.b_d * factor,
            state_radius=s(self.state_radius),
            theta=s(self.theta),
            phi=s(self.phi),
            gamma=s(self.gamma),
        )


def channel_gains(a: float | Sequence[float] | FloatArray, n: int, *, owner: str = "error_bound") -> FloatArray:
    """``a`` as a float64 array of ``n`` positive, finite per-channel gains."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
        raise InvalidInputError(f"{owner}: a must be a positive finite scalar or {n} such gains, got {a!r}")
    return arr


def channel_mask(mask: Sequence[bool] | FloatArray | None, n: int, *, owner: str = "error_bound") -> np.ndarray:
    """``mask`` as a bool array of shape ``(n,)`` (``None`` → every channel estimated)."""
    if mask is None:
        return np.ones(n, dtype=bool)
    arr = np.asarray(mask)
    if arr.shape != (n,) or arr.dtype != bool:
        raise InvalidInputError(f"{owner}: mask must be {n} booleans (True = channel may carry d), got {mask!r}")
    if not arr.any():
        raise InvalidInputError(f"{owner}: mask excludes every channel; nothing to estimate")
    return arr.copy()


@dataclass(frozen=True)
class BoundCoefficients:
    """γ as a function of the lag ``L``: ``γ(L) = sqrt(A·L² + B·L + C) + offset`` (at least 0).

    Precomputed once per observer so the per-update bound costs a few float ops.
    ``offset`` is 0 for the declared class; a given ``gamma`` sets it so that
    ``γ(2T)`` is that value.
    """

    A: float
    B: float
    C: float
    offset: float = 0.0

    def gamma(self, lag_s: float) -> float:
        """``γ`` for lag ``L = lag_s`` seconds."""
        return max(math.sqrt(max(self.A * lag_s * lag_s + self.B * lag_s + self.C, 0.0)) + self.offset, 0.0)


def bound_coefficients(
    assumptions: DisturbanceAssumptions,
    *,
    a: float | Sequence[float] | FloatArray,
    T: float,
    state_dim: int | None = None,
    mask: Sequence[bool] | FloatArray | None = None,
) -> BoundCoefficients:
    """The coefficients of ``γ(L)²`` summed over the estimated channels (see :func:`error_bound`)."""
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
        raise InvalidInputError(f"error_bound: T must be a finite number of seconds > 0, got {T!r}")
    n = _dimension(a, state_dim, mask)
    gains = channel_gains(a, n)
    active = channel_mask(mask, n)
    eta, theta = assumptions.eta, assumptions.theta_bound
    c = -np.expm1(-gains[active] * T) * theta  # (1 − e^{−a_j T})·θ per estimated channel
    k = int(active.sum())
    coef = BoundCoefficients(A=k * eta * eta, B=2.0 * eta * float(c.sum()), C=float(c @ c))
    if assumptions.gamma is None:
        return coef
    return dataclasses.replace(coef, offset=float(assumptions.gamma) - coef.gamma(2.0 * T))


def _dimension(a: float | Sequence[float] | FloatArray, state_dim: int | None, mask: object) -> int:
    candidates = set()
    if np.ndim(a) == 1:
        candidates.add(len(np.asarray(a)))
    if mask is not None:
        candidates.add(len(np.asarray(mask)))
    if state_dim is not None:
        if isinstance(state_dim, bool) or not isinstance(state_dim, int) or state_dim < 1:
            raise InvalidInputError(f"error_bound: state_dim must be an int ≥ 1, got {state_dim!r}")
        candidates.add(state_dim)
    if len(candidates) != 1:
        raise InvalidInputError(
            f"error_bound: the state dimension must follow from exactly one of a, mask, state_dim; got {candidates}"
        )
    return candidates.pop()


def error_bound(
    assumptions: DisturbanceAssumptions,
    *,
    a: float | Sequence[float] | FloatArray,
    T: float,
    state_dim: int | None = None,
    mask: Sequence[bool] | FloatArray | None = None,
    lag: float | None = None,
) -> float:
    """The guaranteed bound ``γ`` on ``‖d̂(t) − d(t)‖₂`` for ``t ≥ T``.

    ``γ = sqrt(Σ_j (η·L + (1 − e^{−a_j T})·θ)²)`` over the estimated channels
    ``j`` (those with ``mask[j]``, whose disturbance is assumed zero otherwise).
    With one gain ``a``, all ``n`` channels and ``L = 2T`` this is
    ``√n·(2ηT + (1 − e^{−aT})·θ)``, the DOB-CBF baseline's bound.

    Args:
        assumptions: The declared constants.
        a: Predictor gain, one value or one per channel (1/s, > 0).
        T: Estimation period (s, > 0).
        state_dim: ``n``, when neither ``a`` nor ``mask`` gives it.
        mask: Channels that may carry a disturbance (True) — others are exact.
        lag: ``L`` in seconds, the longest age of the data behind an estimate
            when it is used; default ``2T`` (the continuous-time law). The
            sampled observer passes its actual lag.

    Raises:
        InvalidInputError: Non-positive ``T``/``a``, inconsistent dimensions.
    """
    coef = bound_coefficients(assumptions, a=a, T=T, state_dim=state_dim, mask=mask)
    L = 2.0 * T if lag is None else lag
    if not (isinstance(L, (int, float)) and math.isfinite(L) and L >= 0):
        raise InvalidInputError(f"error_bound: lag must be a finite number of seconds ≥ 0, got {lag!r}")
    return coef.gamma(float(L))
