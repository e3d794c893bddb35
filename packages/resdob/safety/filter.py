"""The RES-DOB-CBF safety filter and the paper's five methods as its presets.

One filter, :class:`CBFFilter`, with parts switched on or off by a frozen
:class:`FilterConfig`; :func:`method_preset` gives the paper's five methods:

=============== ======= ======= ============
name            CBF     DOB     residual
=============== ======= ======= ============
``ppo-lag``     off     off     off
``cbf``         on      off     off
``dob-cbf``     on      on      off
``res-cbf``     on      off     on
``res-dob-cbf`` on      on      on
=============== ======= ======= ============

Disturbance precedence (methods with DOB): ``context.disturbance`` if it is not
``None``, else the injected ``observer.estimate``. A faulted estimate, one with a
non-finite ``d̂``, or no estimate at all is read as ``d̂ = 0, γ = ∞`` (core's
rule). An infinite ``γ`` with ``robust=True`` makes the robust constraint
unsatisfiable, so the filter returns the backup action (``fallback`` says why)
unless ``config.gamma_cap`` is finite, in which case ``γ = gamma_cap`` is used.

Single environment: :meth:`CBFFilter.filter` takes the fused float path of
:mod:`resdob.safety.fast` (same rows, same exact QP, ≈ 4× faster) whenever it
applies (2 controls, exact solver, relative degree 1–2, ordinary data) and
hands every other step to the vectorised reference path behind
:meth:`CBFFilter.filter_batch`; ``FilterConfig.fast_path=False`` turns it off.
Neither path caches anything between steps; the filter keeps small scratch
buffers, so one instance must not be called from two threads at once.

Backup action (non-finite state, action, residual, constraint data, an
infinite bound, or a violated row the input cannot change):
``config.backup_action`` clipped into the bounds; by default
the zero command, which is "stop" for the speed-commanded Point, Car and F1/10
models. See docs/SAFETY.md.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from resdob.core import (
    METHOD_NAMES,
    ControlAffineModel,
    DisturbanceEstimate,
    DisturbanceObserver,
    FilterResult,
    FloatArray,
    InvalidInputError,
    ResidualJacobian,
    ResidualModel,
    SafetyContext,
    SafetySpec,
    option,
)
from resdob.safety.barriers import SpecBatch, barrier_terms, pack_specs, spec_kinds
from resdob.safety.fast import fused_rows, solve_exact_2d, spec_barriers
from resdob.safety.hocbf import (
    Rows,
    SymbolicHOCBF,
    analytic_rows,
    detect_relative_degree,
    expand_alphas,
    output_terms,
)
from resdob.safety.qp import OsqpQP, normalise_rows, solve_exact

__all__ = [
    "METHODS",
    "BatchFilterResult",
    "CBFFilter",
    "ConstraintSet",
    "FilterConfig",
    "method_preset",
]

_F64 = np.dtype(np.float64)
_ALL = np.logical_and.reduce  # the ufunc itself: no Python-level wrapper on the hot path
_ANY = np.logical_or.reduce

METHODS = METHOD_NAMES
"""The paper's five methods, in its order."""

SolverName = Literal["auto", "osqp", "exact"]


@dataclass(frozen=True)
class FilterConfig:
    """Settings of :class:`CBFFilter`; :func:`method_preset` builds the paper's five."""

    use_cbf: bool = option(True, help="Filter at all; False passes the clipped nominal action (PPO-Lag).")
    use_dob: bool = option(True, help="Add the observer's d̂ to the drift and its bound γ to the margin.")
    use_residual: bool = option(True, help="Use f̂+Δf and ĝ+Δg from the residual model.")
    alphas: tuple[float, ...] = option((3.0, 3.0), help="Linear class-K gains α_1…α_m (1/s); the last repeats.")
    weights: tuple[float, ...] = option((), help="Diagonal of P in ½(u−u_RL)ᵀP(u−u_RL); empty = identity.")
    slack_weight: float = option(100.0, help="Linear weight ρ of the shared slack (rows are unit-normalised).")
    position_indices: tuple[int, int] = option((0, 1), help="State indices of the world position (x, y).")
    heading_index: int = option(2, help="State index of the yaw θ (used by the look-ahead point).")
    lookahead: float = option(0.0, help="Barrier at p + l·(cos θ, sin θ), l in m; > 0 gives relative degree 1.")
    relative_degree: int = option(0, help="HOCBF order m; 0 = detect from the model's structure.")
    disturbance_in_chain: bool = option(True, help="d̂ in the drift of every ψ_i (False: only at the last level).")
    gamma_cap: float = option(math.inf, help="γ used when the bound is infinite/faulted; inf = backup action.")
    backup_action: tuple[float, ...] = option((), help="Backup action (clipped to bounds); empty = zero command.")
    exact_tol: float = option(1e-9, help="Feasibility tolerance of the exact solver (weighted control units).")
    active_tol: float = option(1e-6, help="A row is reported active when within this of its bound.")
    osqp_eps: float = option(1e-8, help="OSQP eps_abs = eps_rel.")
    osqp_max_iter: int = option(4000, help="OSQP iteration limit per solve.")
    osqp_polish: bool = option(True, help="OSQP solution polishing.")
    fast_path: bool = option(
        True, help="Single-env filter() takes the fused float path when exact (False: always the reference path)."
    )

    def __post_init__(self) -> None:
        if not self.alphas or not all(math.isfinite(a) and a > 0 for a in self.alphas):
            raise InvalidInputError(f"FilterConfig: alphas must be finite and > 0, got {self.alphas}")
        if not all(math.isfinite(w) and w > 0 for w in self.weights):
            raise InvalidInputError(f"FilterConfig: weights must be finite and > 0, got {self.weights}")
        if not (math.isfinite(self.slack_weight) and self.slack_weight > 0):
            raise InvalidInputError("FilterConfig: slack_weight must be finite and > 0")
        if len(self.position_indices) != 2 or len(set(self.position_indices)) != 2:
            raise InvalidInputError("FilterConfig: position_indices must be two different indices")
        if not math.isfinite(self.lookahead) or self.lookahead < 0:
            raise InvalidInputError("FilterConfig: lookahead must be finite and ≥ 0")
        if self.relative_degree < 0:
            raise InvalidInputError("FilterConfig: relative_degree must be ≥ 0 (0 = detect)")
        if math.isnan(self.gamma_cap) or self.gamma_cap < 0:
            raise InvalidInputError("FilterConfig: gamma_cap must be ≥ 0 (inf = backup action)")
        if not all(math.isfinite(v) for v in self.backup_action):
            raise InvalidInputError("FilterConfig: backup_action must be finite")
        for name in ("exact_tol", "active_tol", "osqp_eps"):
            if not (getattr(self, name) > 0):
                raise InvalidInputError(f"FilterConfig: {name} must be > 0")
        if self.osqp_max_iter < 1:
            raise InvalidInputError("FilterConfig: osqp_max_iter must be ≥ 1")


_PRESETS: dict[str, dict[str, Any]] = {
    "ppo-lag": {"use_cbf": False, "use_dob": False, "use_residual": False},
    "cbf": {"use_cbf": True, "use_dob": False, "use_residual": False},
    "dob-cbf": {"use_cbf": True, "use_dob": True, "use_residual": False},
    "res-cbf": {"use_cbf": True, "use_dob": False, "use_residual": True},
    "res-dob-cbf": {"use_cbf": True, "use_dob": True, "use_residual": True},
}


def method_preset(name: str, base: FilterConfig | None = None, **overrides: Any) -> FilterConfig:
    """The :class:`FilterConfig` of one of the paper's methods (see :data:`METHODS`).

    Args:
        name: ``"ppo-lag"``, ``"cbf"``, ``"dob-cbf"``, ``"res-cbf"`` or ``"res-dob-cbf"``.
        base: Config whose other fields (gains, weights, …) to keep; default ``FilterConfig()``.
        overrides: Further fields to set.
    """
    if name not in _PRESETS:
        raise InvalidInputError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return dataclasses.replace(base or FilterConfig(), **_PRESETS[name], **overrides)


@dataclass(frozen=True)
class ConstraintSet:
    """The robust HOCBF rows ``a·u ≥ b`` of one or ``N`` states (leading axis ``N``).

    Attributes:
        a: ``(N, K, m)``.
        b: ``(N, K)``: ``‖∂ψ_{m−1}/∂x‖·γ − (∂ψ_{m−1}/∂x·F + ∂ψ_{m−1}/∂t + α_m ψ_{m−1})``.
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


class CBFFilter:
    """Robust high-order CBF-QP safety filter (RES-DOB-CBF and its ablations).

    Args:
        model: Nominal control-affine model ``f̂, ĝ`` (analytic ``jac_f`` used).
        robot_radius: ``r_p`` in metres, added to every obstacle and wall.
        observer: Disturbance observer whose ``.estimate`` is used when the
            context carries none (methods with DOB).
        residual: Residual model ``Δf, Δg`` (required when ``config.use_residual``).
            If it also has ``jac_delta_f(x)`` (``(n, n)`` / ``(N, n, n)``), that
            Jacobian enters the relative-degree-2 chain; otherwise ``Δf`` is frozen
            at the current state inside the chain.
        robust: Subtract ``‖∂ψ_{m−1}/∂x‖·γ`` (DOB methods only).
        solver: ``"exact"`` (1–2 controls), ``"osqp"``, or ``"auto"`` (exact when
            the control has ≤ 2 entries, else OSQP).
        config: Method switches and gains, e.g. ``method_preset("res-dob-cbf")``.
    """

    def __init__(
        self,
        model: ControlAffineModel,
        *,
        robot_radius: float,
        observer: DisturbanceObserver | None = None,
        residual: ResidualModel | None = None,
        robust: bool = True,
        solver: SolverName = "auto",
        config: FilterConfig | None = None,
    ) -> None:
        cfg = config or FilterConfig()
        if not (math.isfinite(robot_radius) and robot_radius >= 0):
            raise InvalidInputError(f"CBFFilter: robot_radius must be finite and ≥ 0, got {robot_radius}")
        if solver not in ("auto", "osqp", "exact"):
            raise InvalidInputError(f"CBFFilter: solver must be 'auto', 'osqp' or 'exact', got {solver!r}")
        m = model.control_dim
        n = model.state_dim
        if solver == "exact" and m > 2:
            raise InvalidInputError(f"CBFFilter: the exact solver handles ≤ 2 controls, the model has {m}")
        if cfg.use_residual and cfg.use_cbf and residual is None:
            raise InvalidInputError("CBFFilter: config.use_residual needs a residual model")
        if any(not 0 <= i < n for i in (*cfg.position_indices, cfg.heading_index)):
            raise InvalidInputError("CBFFilter: position/heading indices outside the state")
        if cfg.weights and len(cfg.weights) != m:
            raise InvalidInputError(f"CBFFilter: weights need {m} entries, got {len(cfg.weights)}")
        if cfg.backup_action and len(cfg.backup_action) != m:
            raise InvalidInputError(f"CBFFilter: backup_action needs {m} entries")
        self.model = model
        self.config = cfg
        self.robot_radius = float(robot_radius)
        self.observer = observer
        self.residual = residual if cfg.use_residual else None
        self.robust = bool(robust)
        self.solver: str = ("exact" if m <= 2 else "osqp") if solver == "auto" else solver
        bounds = model.control_bounds
        self._lo = bounds.lower_array
        self._hi = bounds.upper_array
        self._weights = np.asarray(cfg.weights, dtype=np.float64) if cfg.weights else np.ones(m)
        backup = np.asarray(cfg.backup_action, dtype=np.float64) if cfg.backup_action else np.zeros(m)
        self.backup_action: FloatArray = np.clip(backup, self._lo, self._hi)
        span = self._hi - self._lo
        self._far_lo, self._far_hi = self._lo - 1e6 * span, self._hi + 1e6 * span
        self._n, self._m = n, m
        self._pidx = (int(cfg.position_indices[0]), int(cfg.position_indices[1]))
        extra = (cfg.heading_index,) if cfg.lookahead > 0 else ()
        if cfg.use_cbf:
            self.relative_degree = cfg.relative_degree or detect_relative_degree(model, self._pidx, extra_indices=extra)
        else:
            self.relative_degree = cfg.relative_degree or 0
        self.alphas = expand_alphas(cfg.alphas, max(self.relative_degree, 1))
        self._res_jac = self.residual.jac_delta_f if isinstance(self.residual, ResidualJacobian) else None
        self._symbolic: dict[str, SymbolicHOCBF] = {}
        self._osqp: dict[int, OsqpQP] = {}
        self._pack_cache: tuple[Any, SpecBatch] | None = None
        self._init_fast_path()

    # ------------------------------------------------------------------ helpers
    def _pack(self, specs: Sequence[SafetySpec]) -> SpecBatch:
        cache = self._pack_cache
        if cache is not None and cache[0] is specs:
            return cache[1]
        packed = pack_specs([specs])
        self._pack_cache = (specs, packed)
        return packed

    def _resolve_disturbance(
        self, est: DisturbanceEstimate | None, n_env: int
    ) -> tuple[FloatArray, FloatArray, str | None]:
        """``(d̂ (N, n), γ (N,), reason)`` following the documented precedence."""
        n = self._n
        if not self.config.use_dob:
            return np.zeros((n_env, n)), np.zeros(n_env), None
        if est is None and self.observer is not None:
            est = self.observer.estimate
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

    def _symbolic_for(self, kind: str) -> SymbolicHOCBF:
        if kind not in self._symbolic:
            cfg = self.config
            self._symbolic[kind] = SymbolicHOCBF(
                self.model,
                kind,
                self.relative_degree,
                self.alphas,
                self.robot_radius,
                self._pidx,
                heading_index=cfg.heading_index,
                lookahead=cfg.lookahead,
            )
        return self._symbolic[kind]

    # ---------------------------------------------------------------- constraints
    def _rows(
        self,
        x: FloatArray,
        specs: SpecBatch,
        d_hat: FloatArray,
        spec_lists: Sequence[Sequence[SafetySpec]] | None = None,
    ) -> tuple[Rows, FloatArray, np.ndarray]:
        """Rows for sanitised states; returns ``(rows, h, finite_mask)``."""
        cfg = self.config
        m_order = self.relative_degree
        # One environment: call the model on the (n,) state (its single-state path is
        # the cheap one) and add the batch axis back.
        xm = x[0] if x.shape[0] == 1 else x
        model = self.model
        f = np.asarray(model.f(xm), dtype=np.float64).reshape(x.shape)
        g = np.asarray(model.g(xm), dtype=np.float64).reshape(x.shape[0], self._n, self._m)
        jf = (
            np.asarray(model.jac_f(xm), dtype=np.float64).reshape(x.shape[0], self._n, self._n)
            if m_order == 2
            else None
        )
        if self.residual is not None:
            res = self.residual
            f = f + np.asarray(res.delta_f(xm), dtype=np.float64).reshape(f.shape)
            g = g + np.asarray(res.delta_g(xm), dtype=np.float64).reshape(g.shape)
            if jf is not None and self._res_jac is not None:
                jf = jf + np.asarray(self._res_jac(xm), dtype=np.float64).reshape(jf.shape)
        f_chain = f + d_hat if cfg.disturbance_in_chain else f
        f_last = f + d_hat
        if m_order <= 2:
            out = output_terms(x, f_chain, jf, self._pidx, cfg.heading_index, cfg.lookahead)
            bt = barrier_terms(out.y, specs, self.robot_radius)
            rows = analytic_rows(m_order, self.alphas, out, bt, f_last, g)
            h = bt.h
        else:
            rows, h = self._symbolic_rows(x, specs, spec_lists, f, f_chain, f_last, g)
        # One finiteness test for all row data (an overflowing sum only flags absurd data).
        a = rows.a
        asum = a[..., 0] + a[..., 1] if a.shape[2] == 2 else a.sum(axis=2)
        finite = _ALL(np.isfinite(asum + rows.c + rows.grad_norm), axis=1)
        return rows, h, finite

    def _symbolic_rows(
        self,
        x: FloatArray,
        specs: SpecBatch,
        spec_lists: Sequence[Sequence[SafetySpec]] | None,
        f: FloatArray,
        f_chain: FloatArray,
        f_last: FloatArray,
        g: FloatArray,
    ) -> tuple[Rows, FloatArray]:
        """Relative degree > 2: Drake symbolic chain, one spec at a time (slow path)."""
        if spec_lists is None:
            raise InvalidInputError("CBFFilter: relative degree > 2 needs the specs as SafetyContext objects")
        n_env, k = x.shape[0], specs.num_specs
        a = np.zeros((n_env, k, self._m))
        c = np.zeros((n_env, k))
        norm = np.zeros((n_env, k))
        psi = np.zeros((n_env, k))
        h = np.zeros((n_env, k))
        f_nom = np.asarray(self.model.f(x), dtype=np.float64)
        o = specs.order
        for e in range(n_env):
            offset = f_chain[e] - f_nom[e]
            for jj, spec in enumerate(spec_lists[e]):
                j = o[jj]  # internal row of the caller's spec jj
                sym = self._symbolic_for(spec_kinds([spec])[0])
                psis, grad, dt = sym.evaluate(x[e], spec, offset)
                a[e, j] = grad @ g[e]
                c[e, j] = grad @ f_last[e] + dt + self.alphas[-1] * psis[-1]
                norm[e, j] = np.linalg.norm(grad)
                psi[e, j] = psis[-1]
                h[e, j] = psis[0]
        del f
        return Rows(a, c, norm, psi), h

    def constraints(self, x: FloatArray, context: SafetyContext) -> ConstraintSet:
        """The robust HOCBF rows at one state ``(n,)`` (leading axis of size 1).

        Public so that the verifier and tests can inspect exactly what the QP sees.
        """
        xs = np.asarray(x, dtype=np.float64).reshape(1, -1)
        if xs.shape[1] != self._n or not np.isfinite(xs).all():
            raise InvalidInputError(f"CBFFilter.constraints: need a finite state of size {self._n}")
        specs = pack_specs([context.specs])
        d, gamma, _ = self._resolve_disturbance(context.disturbance, 1)
        rows, h, _ = self._rows(xs, specs, d, [context.specs])
        gam = self._effective_gamma(gamma)
        b = np.where(rows.grad_norm > 0, rows.grad_norm * gam[:, None], 0.0) - rows.c
        o = specs.order
        return ConstraintSet(
            rows.a[:, o], b[:, o], h[:, o], rows.psi_last[:, o], rows.grad_norm[:, o], self.relative_degree
        )

    def _effective_gamma(self, gamma: FloatArray) -> FloatArray:
        if not (self.robust and self.config.use_dob):
            return np.zeros_like(gamma)
        return np.where(np.isfinite(gamma), gamma, self.config.gamma_cap)

    # -------------------------------------------------------------------- core
    def _core(
        self,
        x: FloatArray,
        u_nom: FloatArray,
        specs: SpecBatch,
        est: DisturbanceEstimate | None,
        spec_lists: Sequence[Sequence[SafetySpec]] | None,
    ) -> BatchFilterResult:
        """The one code path behind :meth:`filter` (N = 1) and :meth:`filter_batch`.

        Overflow in the constraint data (absurd but finite states) yields non-finite
        rows, which are caught and answered with the backup action.
        """
        t0 = time.perf_counter()
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            res = self._core_inner(t0, x, u_nom, specs, est, spec_lists)
        if not _ALL(np.isfinite(res.u), axis=None):  # last line of defence: never a non-finite action
            bad = ~_ALL(np.isfinite(res.u), axis=1)
            reasons = list(res.fallback_reason)
            for i in np.flatnonzero(bad):
                reasons[i] = reasons[i] or "numerical failure in the solver"
            res = dataclasses.replace(
                res,
                u=np.where(bad[:, None], self.backup_action, res.u),
                feasible=res.feasible & ~bad,
                fallback=res.fallback | bad,
                fallback_reason=tuple(reasons),
            )
        return res

    def _core_inner(
        self,
        t0: float,
        x: FloatArray,
        u_nom: FloatArray,
        specs: SpecBatch,
        est: DisturbanceEstimate | None,
        spec_lists: Sequence[Sequence[SafetySpec]] | None,
    ) -> BatchFilterResult:
        n_env, k = x.shape[0], specs.num_specs
        cfg = self.config
        ok_x = _ALL(np.isfinite(x), axis=1)
        ok_u = _ALL(np.isfinite(u_nom), axis=1)
        ok_in = ok_x & ok_u
        any_bad_in = not _ALL(ok_in)
        if any_bad_in:
            x = np.where(ok_x[:, None], x, 0.0)
            u0 = np.where(ok_u[:, None], u_nom, self.backup_action)
        else:
            u0 = u_nom
        # Absurd requests (beyond 10⁶ box widths) are clamped there so nothing overflows.
        u0 = np.minimum(np.maximum(u0, self._far_lo), self._far_hi)
        if not cfg.use_cbf:
            out = output_terms(x, x, None, self._pidx, cfg.heading_index, cfg.lookahead)
            bt = barrier_terms(out.y, specs, self.robot_radius)
            h = bt.h if specs.identity_order else bt.h[:, specs.order]
            u = np.minimum(np.maximum(u0, self._lo), self._hi)
            fb = ~ok_in
            if any_bad_in:
                h = np.where(ok_x[:, None], h, np.nan)
                u = np.where(fb[:, None], self.backup_action, u)
            return BatchFilterResult(
                u=u,
                u_nominal=u_nom,
                feasible=np.ones(n_env, dtype=bool),
                slack=np.zeros(n_env),
                active=np.zeros((n_env, k), dtype=bool),
                barriers=h,
                iterations=np.zeros(n_env, dtype=np.int64),
                solve_time_s=time.perf_counter() - t0,
                solver="none",
                fallback=fb,
                fallback_reason=self._reasons(fb, ~ok_x, ~ok_u, None, None, None) if any_bad_in else (None,) * n_env,
            )
        d, gamma, d_reason = self._resolve_disturbance(est, n_env)
        rows, h, finite = self._rows(x, specs, d, spec_lists)
        if self.robust and cfg.use_dob:
            gam = np.where(np.isfinite(gamma), gamma, cfg.gamma_cap)
            # With no specs there is nothing for an unbounded disturbance to break.
            bad_gamma = ~np.isfinite(gam) & (k > 0)
            b = rows.grad_norm * np.where(bad_gamma, 0.0, gam)[:, None] - rows.c
            ok = ok_in & finite & ~bad_gamma
        else:
            bad_gamma = None
            b = -rows.c
            ok = ok_in & finite
        any_fb = not _ALL(ok)
        a_use = rows.a
        if any_fb:
            a_use = np.where(ok[:, None, None], a_use, 0.0)
            b = np.where(ok[:, None] & np.isfinite(b), b, -1.0)
        an, bn, const = normalise_rows(a_use, b, self._weights)
        if self.solver == "exact":
            sol = solve_exact(u0, an, bn, self._weights, self._lo, self._hi, tol=cfg.exact_tol)
            u = sol.u
            feasible = sol.feasible & (const <= 0)
            iterations = np.zeros(n_env, dtype=np.int64)
        else:
            u, feasible, iterations = self._solve_osqp(u0, an, bn, const)
        # A violated row that the input cannot change (a ≈ 0: the relative degree is not
        # uniform there, e.g. a look-ahead point heading straight at a wall) leaves the QP
        # indifferent; the backup action is the safe answer.
        stuck = (const > 0) & ok
        any_stuck = bool(_ANY(stuck))
        use = ok & ~stuck if any_stuck else ok
        if any_fb or any_stuck:
            u = np.where(use[:, None], u, self.backup_action)
            feasible = feasible & use
        # Diagnostics in the constraints' own units: the relaxation needed at u.
        if _ALL(feasible):
            slack = np.zeros(n_env)
        else:
            slack = np.zeros(n_env)
            sel = np.flatnonzero(~feasible & ok)  # only the relaxed environments need it
            if sel.size:
                lhs = _rowdot(a_use[sel], u[sel])
                slack[sel] = np.maximum((b[sel] - lhs).max(axis=1, initial=0.0), const[sel])
        resid = _rowdot(an, u) - bn
        active = (resid <= cfg.active_tol) & (bn > -1e29)
        if any_fb:
            active &= ok[:, None]
        if any_bad_in:
            h = np.where(ok_x[:, None], h, np.nan)
        if not specs.identity_order:  # internal [circles; planes] → the caller's order
            h, active = h[:, specs.order], active[:, specs.order]
        if any_fb or any_stuck:
            reasons = list(self._reasons(~ok, ~ok_x, ~ok_u, finite, bad_gamma, d_reason))
            for i in np.flatnonzero(stuck):
                reasons[i] = "a violated barrier row that the input cannot change (non-uniform relative degree)"
            fallback_reason: tuple[str | None, ...] = tuple(reasons)
        else:
            fallback_reason = (None,) * n_env
        return BatchFilterResult(
            u=u,
            u_nominal=u_nom,
            feasible=feasible,
            slack=slack,
            active=active,
            barriers=h,
            iterations=iterations,
            solve_time_s=time.perf_counter() - t0,
            solver=self.solver,
            fallback=~use,
            fallback_reason=fallback_reason,
        )

    @staticmethod
    def _reasons(
        fb: np.ndarray,
        bad_x: np.ndarray,
        bad_u: np.ndarray,
        finite: np.ndarray | None,
        bad_gamma: np.ndarray | None,
        d_reason: str | None,
    ) -> tuple[str | None, ...]:
        reasons: list[str | None] = [None] * fb.shape[0]
        for i in np.flatnonzero(fb):
            if bad_x[i]:
                reasons[i] = "non-finite state"
            elif bad_u[i]:
                reasons[i] = "non-finite nominal action"
            elif finite is not None and not finite[i]:
                reasons[i] = "non-finite constraint data (model or residual output)"
            elif bad_gamma is not None and bad_gamma[i]:
                reasons[i] = f"disturbance bound is infinite ({d_reason or 'observer not converged'})"
        return tuple(reasons)

    def _solve_osqp(
        self, u0: FloatArray, an: FloatArray, bn: FloatArray, const: FloatArray
    ) -> tuple[FloatArray, np.ndarray, np.ndarray]:
        cfg = self.config
        n_env, k, m = an.shape
        u = np.empty((n_env, m))
        feasible = np.zeros(n_env, dtype=bool)
        iters = np.zeros(n_env, dtype=np.int64)
        for e in range(n_env):
            qp = self._osqp.get(e)
            if qp is None or qp.capacity < k:
                qp = OsqpQP(
                    self._weights,
                    self._lo,
                    self._hi,
                    capacity=max(k, 16),
                    slack_weight=cfg.slack_weight,
                    eps_abs=cfg.osqp_eps,
                    eps_rel=cfg.osqp_eps,
                    max_iter=cfg.osqp_max_iter,
                    polish=cfg.osqp_polish,
                )
                self._osqp[e] = qp
            ue, s, status, it = qp.solve(u0[e], an[e], bn[e])
            iters[e] = it
            if status.startswith("solved") and np.isfinite(ue).all() and math.isfinite(s):
                u[e] = np.clip(ue, self._lo, self._hi)
                feasible[e] = s <= 1e3 * cfg.exact_tol and const[e] <= 0
            elif m <= 2:
                # OSQP failed (iteration limit, numerical trouble): the exact answer is the fallback.
                sol = solve_exact(u0[e : e + 1], an[e : e + 1], bn[e : e + 1], self._weights, self._lo, self._hi)
                u[e] = sol.u[0]
                feasible[e] = bool(sol.feasible[0]) and const[e] <= 0
            else:
                u[e] = self.backup_action
                feasible[e] = False
        return u, feasible, iters

    # ------------------------------------------------------------ fused single env
    def _init_fast_path(self) -> None:
        """Decide whether :meth:`filter` may take the fused float path, and set up its buffers.

        Eligible: 2 controls, and either no CBF (PPO-Lag) or the exact solver with
        relative degree 1 or 2 (the analytic rows). Anything else, and any step with
        unusual data, takes the reference path :meth:`_core`.
        """
        cfg = self.config
        order = self.relative_degree
        look = cfg.lookahead > 0
        self._fast = (
            bool(cfg.fast_path)
            and self._m == 2
            and (not cfg.use_cbf or (self.solver == "exact" and order in (1, 2)))
            and not (look and cfg.heading_index in self._pidx)
        )
        if not self._fast:
            return
        n = self._n
        i0, i1 = self._pidx
        r = 2 * max(order, 1)
        # The r basis rows B (∂y/∂x, then ∂ẏ/∂x) and W = [F_last | G | Bᵀ], so that one
        # product B·W gives both B·[F_last | G] and the Gram matrix B·Bᵀ.
        basis = np.zeros((r, n))
        basis[0, i0] = 1.0
        basis[1, i1] = 1.0
        self._basis = basis
        self._w = np.zeros((n, 3 + r))
        sq = np.sqrt(self._weights)
        self._sq_t = (float(sq[0]), float(sq[1]))
        self._lo_t = (float(self._lo[0]), float(self._lo[1]))
        self._hi_t = (float(self._hi[0]), float(self._hi[1]))
        self._far_t = (float(self._far_lo[0]), float(self._far_lo[1]), float(self._far_hi[0]), float(self._far_hi[1]))

    def _estimate_fast(self, context: SafetyContext) -> tuple[FloatArray | None, float] | None:
        """``(d̂ or None, γ used in the margin)``, or ``None`` when the reference path must decide."""
        cfg = self.config
        if not cfg.use_dob:
            return None, 0.0
        est = context.disturbance
        if est is None and self.observer is not None:
            est = self.observer.estimate
        if est is None or est.fault is not None:
            return None
        d = est.d_hat
        if type(d) is not np.ndarray or d.dtype != np.float64:
            d = np.asarray(d, dtype=np.float64)
        if d.shape != (self._n,):
            return None
        bound = est.bound
        if type(bound) is float:
            gamma = bound
        else:
            garr = np.asarray(bound, dtype=np.float64)
            if garr.size != 1 or garr.ndim > 1:
                return None
            gamma = float(garr.reshape(-1)[0])
        if not math.isfinite(sum(d.tolist())) or math.isnan(gamma) or gamma < 0:
            return None
        if not self.robust:
            return d, 0.0
        if gamma == math.inf:
            gamma = cfg.gamma_cap
            if not math.isfinite(gamma):
                return None
        return d, gamma

    def _filter_fast(self, xa: FloatArray, ua: FloatArray, context: SafetyContext) -> FilterResult | None:
        """One step on the fused float path; ``None`` hands the step to the reference path.

        Agrees with :meth:`_core` (tests: 1e-9 on the action, same feasibility and
        active set); it returns ``None`` for non-finite data, an observer fault, an
        uncontrollable row or an infeasible hard QP, which the reference path handles.
        """
        t0 = time.perf_counter()
        cfg = self.config
        xl = xa.tolist()
        u0x, u0y = ua.tolist()
        flo0, flo1, fhi0, fhi1 = self._far_t
        if not (math.isfinite(sum(xl)) and flo0 <= u0x <= fhi0 and flo1 <= u0y <= fhi1):
            return None
        i0, i1 = self._pidx
        yx, yy = xl[i0], xl[i1]
        look = cfg.lookahead
        if look > 0:
            th = xl[cfg.heading_index]
            lc, ls = look * math.cos(th), look * math.sin(th)
            yx, yy = yx + lc, yy + ls
        specs = context.specs
        lo0, lo1 = self._lo_t
        hi0, hi1 = self._hi_t
        if not cfg.use_cbf:
            hs0 = spec_barriers(specs, (yx, yy), self.robot_radius)
            if hs0 is None:
                return None
            u = np.array([min(max(u0x, lo0), hi0), min(max(u0y, lo1), hi1)])
            return FilterResult(
                u=u,
                u_nominal=ua,
                feasible=True,
                slack=0.0,
                active=(),
                barriers=np.array(hs0, dtype=np.float64),
                iterations=0,
                solve_time_s=time.perf_counter() - t0,
                solver="none",
            )
        dist = self._estimate_fast(context)
        if dist is None:
            return None
        d, gam = dist
        n = self._n
        order = self.relative_degree
        model = self.model
        f = _as(model.f(xa), (n,))
        g = _as(model.g(xa), (n, 2))
        jf = _as(model.jac_f(xa), (n, n)) if order == 2 else None
        res = self.residual
        w = self._w  # [F_last | G | Bᵀ], filled in place
        if res is not None:
            f = f + _as(res.delta_f(xa), (n,))
            np.add(g, _as(res.delta_g(xa), (n, 2)), out=w[:, 1:3])
            if jf is not None and self._res_jac is not None:
                jf = jf + _as(self._res_jac(xa), (n, n))
        else:
            w[:, 1:3] = g
        if d is not None:
            f_last = np.add(f, d, out=w[:, 0])
            f_chain = f_last if cfg.disturbance_in_chain else f
        else:
            w[:, 0] = f_chain = f
        basis = self._basis
        fc = f_chain.tolist()
        fcx, fcy = fc[i0], fc[i1]
        if look > 0:
            hi_ = cfg.heading_index
            fth = fc[hi_]
            fcx, fcy = fcx - ls * fth, fcy + lc * fth
            basis[0, hi_] = -ls
            basis[1, hi_] = lc
        if jf is not None:
            if look > 0:
                jh = jf[hi_]
                basis[2] = jf[i0] - ls * jh
                basis[3] = jf[i1] + lc * jh
                basis[2, hi_] -= lc * fth
                basis[3, hi_] -= ls * fth
            elif i1 == i0 + 1:
                basis[2:4] = jf[i0 : i0 + 2]
            else:
                basis[2] = jf[i0]
                basis[3] = jf[i1]
        w[:, 3:] = basis.T
        bw = (basis @ w).tolist()  # r rows: B·F_last, B·G (2), B·Bᵀ (r)
        rows = fused_rows(
            specs,
            order,
            self.alphas,
            (yx, yy),
            (fcx, fcy),
            self.robot_radius,
            bw,
            gam,
            self._sq_t,
            (u0x, u0y),
        )
        if rows is None:
            return None
        flat, hs, r_min = rows
        atol = cfg.active_tol
        if r_min >= -cfg.exact_tol and lo0 <= u0x <= hi0 and lo1 <= u0y <= hi1:
            ux, uy = u0x, u0y  # stage 0: the nominal action is safe
            active = tuple([i for i, r in enumerate(flat[3::4]) if r <= atol])
        else:
            ax, ay, bs = flat[0::4], flat[1::4], flat[2::4]
            sol = solve_exact_2d((u0x, u0y), ax, ay, bs, self._sq_t, self._lo_t, self._hi_t, cfg.exact_tol)
            if sol is None:  # the hard QP is infeasible: slack, on the reference path
                return None
            ux, uy, _ = sol
            active = tuple([i for i, (p, q, c) in enumerate(zip(ax, ay, bs)) if p * ux + q * uy - c <= atol])
        return FilterResult(
            u=np.array([ux, uy]),
            u_nominal=ua,
            feasible=True,
            slack=0.0,
            active=active,
            barriers=np.array(hs, dtype=np.float64),
            iterations=0,
            solve_time_s=time.perf_counter() - t0,
            solver="exact",
        )

    # ------------------------------------------------------------------ public
    def filter(self, x: FloatArray, u_nominal: FloatArray, context: SafetyContext) -> FilterResult:
        """Safe action for one state (see :class:`resdob.core.SafetyFilter`).

        Never raises on non-finite input (backup action, ``fallback`` set); a
        wrongly shaped state or action raises :class:`InvalidInputError`.
        """
        xa = np.asarray(x, dtype=np.float64)
        ua = np.asarray(u_nominal, dtype=np.float64)
        if xa.shape != (self._n,) or ua.shape != (self._m,):
            raise InvalidInputError(
                f"CBFFilter.filter: need x ({self._n},) and u ({self._m},), got {xa.shape}, {ua.shape}"
            )
        if self._fast:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                fast = self._filter_fast(xa, ua, context)
            if fast is not None:
                return fast
        specs = self._pack(context.specs)
        res = self._core(xa[None, :], ua[None, :], specs, context.disturbance, [context.specs])
        return res.result(0)

    def filter_batch(
        self,
        x: FloatArray,
        u_nominal: FloatArray,
        specs: SpecBatch | Sequence[SafetyContext],
        disturbance: DisturbanceEstimate | None = None,
    ) -> BatchFilterResult:
        """Filter ``N`` environments at once; same results as ``N`` calls of :meth:`filter`.

        Args:
            x: States ``(N, n)``.
            u_nominal: Nominal actions ``(N, m)``.
            specs: Packed specs (:func:`resdob.safety.pack_specs`), or one context per env.
            disturbance: Batched estimate (``d_hat (N, n)``, ``bound`` scalar or ``(N,)``);
                when ``None`` and ``specs`` are contexts, each context's own estimate is used.
        """
        xa = np.asarray(x, dtype=np.float64)
        ua = np.asarray(u_nominal, dtype=np.float64)
        if xa.ndim != 2 or xa.shape[1] != self._n or ua.shape != (xa.shape[0], self._m):
            raise InvalidInputError(
                f"CBFFilter.filter_batch: need x (N, {self._n}) and u (N, {self._m}), got {xa.shape}, {ua.shape}"
            )
        spec_lists: list[Sequence[SafetySpec]] | None = None
        if isinstance(specs, SpecBatch):
            packed = specs
        else:
            contexts = list(specs)
            spec_lists = [c.specs for c in contexts]
            packed = pack_specs(contexts)
            if disturbance is None and self.config.use_dob:
                disturbance = _stack_estimates([c.disturbance for c in contexts], self._n)
        if packed.num_envs != xa.shape[0]:
            raise InvalidInputError(f"filter_batch: {packed.num_envs} spec sets for {xa.shape[0]} states")
        return self._core(xa, ua, packed, disturbance, spec_lists)


def _as(v: Any, shape: tuple[int, ...]) -> FloatArray:
    """``v`` as a float64 array of ``shape`` (no copy when it already is one)."""
    if type(v) is np.ndarray and v.dtype is _F64 and v.shape == shape:
        return v
    return np.asarray(v, dtype=np.float64).reshape(shape)


def _rowdot(a: FloatArray, u: FloatArray) -> FloatArray:
    """``a[e, k]·u[e]`` for rows ``(N, K, m)`` and actions ``(N, m)``."""
    if a.shape[2] == 2:
        return a[..., 0] * u[:, 0:1] + a[..., 1] * u[:, 1:2]
    return np.matmul(a, u[:, :, None])[..., 0]


def _stack_estimates(ests: Sequence[DisturbanceEstimate | None], n: int) -> DisturbanceEstimate | None:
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
