"""What the filter hands back: the constraint rows it built and the batched result."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from resdob.core import FilterResult, FloatArray

__all__ = ["BatchFilterResult", "ConstraintSet"]


@dataclass(frozen=True)
class ConstraintSet:
    """The robust HOCBF rows ``a·u ≥ b`` of one or ``N`` states (leading axis ``N``).

    Attributes:
        a: ``(N, K, m)``.
        b: ``(N, K)``: ``‖∂ψ_{m−1}/∂x‖·γ − (∂ψ_{m−1}/∂x·F + ∂ψ_{m−1}/∂t + α_m ψ_{m−1})``, or with
            per-row bounds ``Σ_i |∂ψ_{m−1}/∂x_i|·γ_i − (…)``; for ``ū⁺`` when the estimate models the lag.
        barriers: ``h`` per spec, ``(N, K)``.
        psi_last: ``ψ_{m−1}``, ``(N, K)``.
        grad_norm: ``‖∂ψ_{m−1}/∂x‖``, ``(N, K)``.
        order: Relative degree ``m``.
    """

    a: FloatArray
    b: FloatArray
    barriers: FloatArray
    psi_last: FloatArray
    grad_norm: FloatArray
    order: int


@dataclass(frozen=True)
class BatchFilterResult:
    """:class:`FilterResult` for ``N`` environments, as arrays.

    Attributes:
        u: ``(N, m)``, finite and inside the bounds.
        u_nominal: ``(N, m)``.
        feasible: ``(N,)``.
        slack: ``(N,)`` largest relaxation, in the constraints' units (0 when feasible).
        active: ``(N, K)`` booleans (indices into the specs).
        barriers: ``(N, K)``.
        iterations: ``(N,)``.
        solve_time_s: Wall time of the whole batch.
        solver: Path used.
        fallback: ``(N,)`` booleans: backup action returned.
        fallback_reason: Reason per environment (``None`` where none).
    """

    u: FloatArray
    u_nominal: FloatArray
    feasible: np.ndarray
    slack: FloatArray
    active: np.ndarray
    barriers: FloatArray
    iterations: np.ndarray
    solve_time_s: float
    solver: str
    fallback: np.ndarray
    fallback_reason: tuple[str | None, ...]

    @property
    def intervention(self) -> FloatArray:
        """``‖u − u_nominal‖₂`` per environment."""
        return np.sqrt(((self.u - self.u_nominal) ** 2).sum(axis=1))

    def result(self, i: int) -> FilterResult:
        """Environment ``i`` as a :class:`FilterResult` (``solve_time_s`` is the batch's share)."""
        n = self.u.shape[0]
        fb = bool(self.fallback[i])
        return FilterResult(
            u=self.u[i],
            u_nominal=self.u_nominal[i],
            feasible=bool(self.feasible[i]),
            slack=float(self.slack[i]),
            active=tuple(np.flatnonzero(self.active[i]).tolist()),
            barriers=self.barriers[i],
            iterations=int(self.iterations[i]),
            solve_time_s=self.solve_time_s / n,
            solver="fallback" if fb else self.solver,
            fallback=self.fallback_reason[i],
        )
