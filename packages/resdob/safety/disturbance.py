"""How the filter reads a disturbance estimate: fail-safe, for ``N`` environments.

A faulted estimate, one with a non-finite ``d̂``, or no estimate at all is read
as ``d̂ = 0, γ = ∞`` (core's rule), environment by environment where the
estimate says which are faulted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from resdob.core import DisturbanceEstimate, FloatArray, InvalidInputError

__all__ = ["resolve_disturbance", "resolve_input_lag", "resolve_row_bound", "stack_estimates"]

_ALL = np.logical_and.reduce
_ANY = np.logical_or.reduce


def _per_env(value: FloatArray, n_env: int, width: int, what: str) -> FloatArray:
    """``value`` as ``(N, width)``: one row per environment, or one ``(width,)`` row for all of them.

    Raises:
        InvalidInputError: Any other shape.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (n_env, width):
        return arr
    if arr.shape != (width,):
        raise InvalidInputError(f"CBFFilter: {what} shape {arr.shape} does not fit {n_env} × {width}")
    return np.broadcast_to(arr, (n_env, width))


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
    d = _per_env(est.d_hat, n_env, n, "d_hat")
    gamma = np.asarray(est.bound, dtype=np.float64)
    if gamma.shape != (n_env,):
        if gamma.ndim != 0:
            raise InvalidInputError(f"CBFFilter: bound shape {gamma.shape} does not fit {n_env} environments")
        gamma = np.full(n_env, float(gamma))
    if mask is not None:
        # Only the environments the observer reset are faulted: they get d̂ = 0 and γ = inf
        # (the most conservative margin), the healthy ones keep their estimates.
        d = np.where(mask[:, None], 0.0, d)
        gamma = np.where(mask, np.inf, gamma)
    bad = ~_ALL(np.isfinite(d), axis=1) | np.isnan(gamma) | (gamma < 0)
    if _ANY(bad):
        d = np.where(bad[:, None], 0.0, d)
        gamma = np.where(bad, np.inf, gamma)
        return d, gamma, "non-finite disturbance estimate"
    if mask is not None:
        return d, gamma, f"observer fault: {est.fault}"
    return d, gamma, None


def resolve_input_lag(
    est: DisturbanceEstimate | None, m: int, n_env: int
) -> tuple[FloatArray, FloatArray, np.ndarray] | None:
    """``(ū (N, m), β (m,), bad (N,))`` of an estimate that models the actuators' lag, else ``None``.

    ``bad`` marks the environments whose ``ū`` is not finite: their constraint
    cannot be stated, so the filter answers them with the backup action (fail
    closed). A malformed ``β`` (not ``(m,)``, or outside ``(0, 1]``) is a
    programming error and raises.
    """
    if est is None or est.input_state is None:
        return None
    u_bar = _per_env(est.input_state, n_env, m, "input_state")
    if est.input_gain is None:
        raise InvalidInputError("CBFFilter: an estimate with input_state needs input_gain")
    beta = np.asarray(est.input_gain, dtype=np.float64)
    if beta.shape != (m,) or not _ALL((beta > 0) & (beta <= 1)):
        raise InvalidInputError(f"CBFFilter: input_gain must be (m,) = ({m},) in (0, 1], got {beta!r}")
    bad = ~_ALL(np.isfinite(u_bar), axis=1)
    if _ANY(bad):
        u_bar = np.where(bad[:, None], 0.0, u_bar)
    return u_bar, beta, bad


def resolve_row_bound(est: DisturbanceEstimate | None, n: int, n_env: int) -> FloatArray | None:
    """The per-row bounds ``γ_i`` of an estimate as ``(N, n)``, ``inf`` where they do not apply, else ``None``.

    They apply to a healthy environment whose ``bound`` is finite and whose row
    bounds are all finite and ``≥ 0``; everywhere else (faulted, not converged,
    malformed) the filter keeps the Euclidean ``bound`` and its fail-safe reading.
    """
    if est is None or est.row_bound is None:
        return None
    rb = _per_env(est.row_bound, n_env, n, "row_bound")
    gamma = np.broadcast_to(np.asarray(est.bound, dtype=np.float64), (n_env,))
    use = np.isfinite(gamma) & _ALL(np.isfinite(rb) & (rb >= 0), axis=1)
    if est.fault is not None:
        mask = None if est.faulted is None else np.asarray(est.faulted, dtype=bool)
        use = use & (~mask if mask is not None and mask.shape == (n_env,) else False)
    return np.where(use[:, None], rb, np.inf)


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
    t = max(int(e.t_ns) for e in ests if e is not None)
    row_bound = None
    if any(e is not None and e.row_bound is not None for e in ests):
        row_bound = np.full((len(ests), n), np.inf)  # an environment without row bounds keeps the Euclidean one
        for i, e in enumerate(ests):
            if e is not None and e.fault is None and e.row_bound is not None:
                row_bound[i] = np.asarray(e.row_bound, dtype=np.float64)
    lagged = [e for e in ests if e is not None and e.input_state is not None]
    if not lagged:
        return DisturbanceEstimate(t_ns=t, d_hat=d, bound=gamma, row_bound=row_bound)
    # ū for every environment or none: one without it (or missing) cannot be read as ū = 0
    u_bar = np.full((len(ests), np.asarray(lagged[0].input_state).shape[-1]), np.nan)
    for i, e in enumerate(ests):
        if e is not None and e.input_state is not None:
            u_bar[i] = np.asarray(e.input_state, dtype=np.float64)
    return DisturbanceEstimate(
        t_ns=t, d_hat=d, bound=gamma, input_state=u_bar, input_gain=lagged[0].input_gain, row_bound=row_bound
    )
