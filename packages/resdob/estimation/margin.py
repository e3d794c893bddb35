"""Turning a disturbance estimate and its bound into the robust CBF term.

For a CBF of relative degree ``m`` with ``ψ_0 = h`` and
``ψ_i = ψ̇_{i−1} + β_i(ψ_{i−1})``, a disturbance entering ``ẋ`` adds
``∂ψ_{m−1}/∂x · d`` to ``ψ̇_{m−1}``. With ``d = d̂ + e``, ``‖e‖ ≤ γ``, the
worst case over ``e`` is ``∂ψ_{m−1}/∂x · d̂ − ‖∂ψ_{m−1}/∂x‖·γ``, which is what
the robust constraint ``K(t, x, u) + β_m(ψ_{m−1}) ≥ 0`` of the paper adds.
This assumes the disturbance is *matched* at level ``m`` (it does not enter
``ψ̇_i`` for ``i < m−1``); the observer's channel mask is how that is declared.

These are plain functions of numbers and arrays so that the safety package can
call them without depending on this one's classes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from resdob.core import FloatArray, InvalidInputError


def _grad(grad_psi: Any, mask: Any) -> FloatArray:
    g = np.asarray(grad_psi, dtype=np.float64)
    if g.ndim == 0:
        raise InvalidInputError(f"robust margin: grad_psi must have shape (..., n), got a scalar {grad_psi!r}")
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != g.shape[-1:] or m.dtype != bool:
            raise InvalidInputError(f"robust margin: mask must be {g.shape[-1]} booleans, got {mask!r}")
        g = np.where(m, g, 0.0)
    return g


def _out(value: FloatArray) -> float | FloatArray:
    return float(value) if np.ndim(value) == 0 else np.asarray(value)


def robust_margin(grad_psi: Any, bound: Any, *, mask: Any = None) -> float | FloatArray:
    """``‖∂ψ_{m−1}/∂x‖₂ · γ``: how much the CBF constraint must be tightened.

    Args:
        grad_psi: ``∂ψ_{m−1}/∂x``, shape ``(n,)`` or ``(..., n)`` (one row per
            constraint or per environment).
        bound: ``γ`` (scalar, or broadcastable to ``grad_psi.shape[:-1]``).
            ``inf`` or NaN (no assumptions, not converged, faulted) gives an
            infinite margin wherever the gradient is non-zero — the most
            conservative answer — and 0 where the disturbance cannot act.
        mask: Optional ``(n,)`` booleans: channels that may carry ``d``; the
            gradient in the other channels is ignored (the error there is 0).

    Returns:
        A float for a single gradient and scalar bound, else an array of shape
        ``broadcast(grad_psi.shape[:-1], bound.shape)``. Never NaN, never < 0.

    Raises:
        InvalidInputError: A negative bound, a scalar gradient, a bad mask.
    """
    g = _grad(grad_psi, mask)
    gamma = np.asarray(bound, dtype=np.float64)
    if np.any(gamma < 0):
        raise InvalidInputError(f"robust margin: bound must be ≥ 0, got {bound!r}")
    gamma = np.where(np.isnan(gamma), np.inf, gamma)
    norm = np.sqrt((g * g).sum(axis=-1))
    norm = np.where(np.isfinite(norm), norm, np.inf)
    with np.errstate(invalid="ignore"):
        margin = np.where(norm == 0.0, 0.0, norm * gamma)
    return _out(margin)


def robust_disturbance_term(grad_psi: Any, d_hat: Any, bound: Any, *, mask: Any = None) -> float | FloatArray:
    """``∂ψ_{m−1}/∂x · d̂ − ‖∂ψ_{m−1}/∂x‖·γ``: the disturbance's worst-case share.

    Add this to the left side of the CBF constraint: it is ≤ the true
    ``∂ψ_{m−1}/∂x · d`` whenever ``‖d̂ − d‖ ≤ γ``. A non-finite ``d̂`` (row) is
    treated as a faulted estimate: ``d̂ = 0`` and ``γ = inf``.

    Args:
        grad_psi: ``∂ψ_{m−1}/∂x``, shape ``(n,)`` or ``(..., n)``.
        d_hat: Disturbance estimate, shape ``(n,)`` or broadcastable to ``grad_psi``.
        bound: ``γ``, as in :func:`robust_margin`.
        mask: As in :func:`robust_margin`.

    Returns:
        A float for one gradient, else an array; ``-inf`` when the bound is
        infinite and the gradient is non-zero.
    """
    g = _grad(grad_psi, mask)
    d = np.asarray(d_hat, dtype=np.float64)
    if d.ndim == 0 or d.shape[-1] != g.shape[-1]:
        raise InvalidInputError(f"robust margin: d_hat must have shape (..., {g.shape[-1]}), got {d.shape}")
    finite = np.isfinite(d).all(axis=-1)
    gamma = np.where(finite, np.asarray(bound, dtype=np.float64), np.inf)
    d = np.where(np.isfinite(d), d, 0.0)
    nominal = (g * d).sum(axis=-1)
    return _out(nominal - np.asarray(robust_margin(g, gamma)))
