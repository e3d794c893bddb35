"""How the filter reads a disturbance estimate: fail-safe, for ``N`` environments.

A faulted estimate, one with a non-finite ``d̂``, or no estimate at all is read
as ``d̂ = 0, γ = ∞`` (core's rule), environment by environment where the
estimate says which are faulted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from resdob.core import DisturbanceEstimate, FloatArray, InvalidInputError

__all__ = ["resolve_disturbance", "stack_estimates"]

_ALL = np.logical_and.reduce
_ANY = np.logical_or.reduce


def resolve_disturbance(
    est: DisturbanceEstimate | None, n: int, n_env: int
) -> tuple[FloatArray, FloatArray, str | None]:
    """``(d̂ (N, n), γ (N,), reason)`` of an estimate, read the fail-safe way.

    No estimate, a fault, a non-finite ``d̂`` or a NaN/negative ``γ`` give
    ``d̂ = 0, γ = ∞`` (for the faulted environments only when the estimate
    names them in ``faulted``) and a reason; a healthy estimate gives its own
    ``d̂, γ`` broadcast to ``N`` environments and no reason.
    """
    if est is None:
        return np.zeros((n_env, n)), np.full(n_env, np.inf), "no disturbance estimate"
    mask = None
    if est.fault is not None:
        mask = None if est.faulted is None else np.asarray(est.faulted, dtype=bool)
        if mask is None or mask.shape != (n_env,) or _ALL(mask):
            return np.zeros((n_env, n)), np.full(n_env, np.inf), f"observer fault: {est.fault}"
    d = np.asarray(est.d_hat, dtype=np.float64)
    gamma = np.asarray(est.bound, dtype=np.float64)
    if d.shape != (n_env, n):
        if d.shape != (n,):
            raise InvalidInputError(f"CBFFilter: d_hat shape {d.shape} does not fit {n_env} × {n}")
        d = d[None, :]
    if gamma.shape != (n_env,):
        if gamma.ndim != 0:
            raise InvalidInputError(f"CBFFilter: bound shape {gamma.shape} does not fit {n_env} environments")
        gamma = np.full(n_env, float(gamma))
    if mask is not None:
        # Only the environments the observer reset are faulted: they get d̂ = 0 and γ = inf
        # (the most conservative margin), the healthy ones keep their estimates.
        d = np.where(mask[:, None], 0.0, np.broadcast_to(d, (n_env, n)))
        gamma = np.where(mask, np.inf, gamma)
    bad = ~_ALL(np.isfinite(d), axis=1) | np.isnan(gamma) | (gamma < 0)
    if _ANY(bad):
        d = np.where(bad[:, None], 0.0, d)
        gamma = np.where(bad, np.inf, gamma)
        return d, gamma, "non-finite disturbance estimate"
    if mask is not None:
        return d, gamma, f"observer fault: {est.fault}"
    if d.shape[0] != n_env:
        d = np.broadcast_to(d, (n_env, n))
    return d, gamma, None


def stack_estimates(ests: Sequence[DisturbanceEstimate | None], n: int) -> DisturbanceEstimate | None:
    """One batched estimate from per-environment ones (missing/faulted → d̂ = 0, γ = ∞)."""
    if all(e is None for e in ests):
        return None
    d = np.zeros((len(ests), n))
    gamma = np.full(len(ests), np.inf)
    for i, e in enumerate(ests):
        if e is not None and e.fault is None:
            d[i] = np.asarray(e.d_hat, dtype=np.float64)
            gamma[i] = float(np.asarray(e.bound, dtype=np.float64))
    return DisturbanceEstimate(t_ns=max(int(e.t_ns) for e in ests if e is not None), d_hat=d, bound=gamma)
