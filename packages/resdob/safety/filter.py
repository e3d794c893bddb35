"""The RES-DOB-CBF safety filter: one :class:`CBFFilter`, switched by a frozen :class:`FilterConfig`.

The paper's five methods are presets of it (:mod:`resdob.safety.presets`).

Disturbance precedence (methods with DOB): ``context.disturbance`` if it is not
``None``, else the injected ``observer.estimate``. A faulted estimate, one with a
non-finite ``d̂``, or no estimate at all is read as ``d̂ = 0, γ = ∞`` (core's
rule, :mod:`resdob.safety.disturbance`). An infinite ``γ`` with ``robust=True``
makes the robust constraint unsatisfiable, so the filter returns the backup
action (``fallback`` says why) unless ``config.gamma_cap`` is finite, in which
case ``γ = gamma_cap`` is used.

Three solve paths, one per module:

* the fused float path for one environment (:class:`resdob.safety.fused.FusedStep`:
  same rows, same exact QP, without numpy's per-call overhead), which
  :meth:`CBFFilter.filter` takes whenever it applies (2 controls, exact solver,
  relative degree 1–2, ordinary data); ``FilterConfig.fast_path=False`` turns it off;
* the vectorised reference path behind :meth:`CBFFilter.filter_batch` (and
  every step the fused path hands back), with the exact solver
  (:func:`resdob.safety.qp.solve_exact`) or
* OSQP (:class:`resdob.safety.qp.OsqpBatch`).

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
from typing import Any

import numpy as np

from resdob.core import (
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
)
from resdob.safety.barriers import SpecBatch, barrier_terms, pack_specs, spec_kinds
from resdob.safety.circulation import circulate
from resdob.safety.config import FilterConfig, SolverName
from resdob.safety.disturbance import resolve_disturbance, resolve_input_lag, resolve_row_bound, stack_estimates
from resdob.safety.fused import FusedStep
from resdob.safety.hocbf import (
    Rows,
    SymbolicHOCBF,
    analytic_rows,
    detect_relative_degree,
    expand_alphas,
    output_terms,
)
from resdob.safety.qp import OsqpBatch, normalise_rows, solve_exact
from resdob.safety.results import BatchFilterResult, ConstraintSet

__all__ = ["CBFFilter"]

_ALL = np.logical_and.reduce  # the ufunc itself: no Python-level wrapper on the hot path
_ANY = np.logical_or.reduce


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
        self._osqp = OsqpBatch(
            self._weights,
            self._lo,
            self._hi,
            self.backup_action,
            slack_weight=cfg.slack_weight,
            eps=cfg.osqp_eps,
            max_iter=cfg.osqp_max_iter,
            polish=cfg.osqp_polish,
            exact_tol=cfg.exact_tol,
        )
        self._pack_cache: tuple[Any, SpecBatch] | None = None
        self._fused = (
            FusedStep(
                model,
                cfg,
                residual=self.residual,
                residual_jacobian=self._res_jac,
                robust=self.robust,
                order=self.relative_degree,
                alphas=self.alphas,
                robot_radius=self.robot_radius,
                position_indices=self._pidx,
                weights=self._weights,
                lower=self._lo,
                upper=self._hi,
                far_lower=self._far_lo,
                far_upper=self._far_hi,
            )
            if FusedStep.applies(cfg, m, self.solver, self.relative_degree, self._pidx)
            else None
        )

    # ------------------------------------------------------------------ helpers
    def _pack(self, specs: Sequence[SafetySpec]) -> SpecBatch:
        cache = self._pack_cache
        if cache is not None and cache[0] is specs:
            return cache[1]
        packed = pack_specs([specs])
        self._pack_cache = (specs, packed)
        return packed

    def _in_use(self, est: DisturbanceEstimate | None) -> DisturbanceEstimate | None:
        """The estimate the step uses: the given one, else the observer's (read once per step)."""
        if est is None and self.config.use_dob and self.observer is not None:
            return self.observer.estimate
        return est

    def _disturbance(self, est: DisturbanceEstimate | None, n_env: int) -> tuple[FloatArray, FloatArray, str | None]:
        """``(d̂ (N, n), γ (N,), reason)`` of the estimate in use (:meth:`_in_use`), the documented way."""
        if not self.config.use_dob:
            return np.zeros((n_env, self._n)), np.zeros(n_env), None
        return resolve_disturbance(est, self._n, n_env)

    def _row_bounds(self, est: DisturbanceEstimate | None, n_env: int) -> FloatArray | None:
        """Per-row bounds ``(N, n)`` of the estimate in use (robust DOB filters only), else ``None``."""
        if not (self.robust and self.config.use_dob):
            return None
        return resolve_row_bound(est, self._n, n_env)

    @staticmethod
    def _margin(rows: Rows, gam: FloatArray, row_bound: FloatArray | None) -> FloatArray:
        """``‖∂ψ/∂x‖₂·γ``, or ``Σ_i |∂ψ/∂x_i|·γ_i`` (Hölder) where per-row bounds apply: ``(N, K)``."""
        margin = np.where(rows.grad_norm > 0, rows.grad_norm * gam[:, None], 0.0)
        if row_bound is None or rows.grad is None:
            return margin
        use: np.ndarray = _ALL(np.isfinite(row_bound), axis=1)
        if not use.any():
            return margin
        per_row = np.abs(rows.grad) @ np.where(use[:, None], row_bound, 0.0)[:, :, None]
        return np.where(use[:, None], per_row[..., 0], margin)

    def _lagged_rows(
        self, a: FloatArray, b: FloatArray, est: DisturbanceEstimate | None, n_env: int
    ) -> tuple[FloatArray, FloatArray, np.ndarray | None]:
        """The rows ``a·ū⁺ ≥ b`` for the input at the end of the next period, ``ū⁺ = ū + β·(u − ū)``.

        Only for an estimate that models the actuators' lag (DOB methods with
        ``input_state``): the row becomes ``(β∘a)·u ≥ b − a·((1 − β)∘ū)``. Returns the
        rows and the ``(N,)`` mask of environments whose ``ū`` is not finite (``None``:
        no lag, rows unchanged).
        """
        if not self.config.use_dob:
            return a, b, None
        lag = resolve_input_lag(est, self._m, n_env)
        if lag is None:
            return a, b, None
        u_bar, beta, bad = lag
        return a * beta, b - _rowdot(a, (1.0 - beta) * u_bar), bad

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
        *,
        with_grad: bool = False,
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
            rows = analytic_rows(m_order, self.alphas, out, bt, f_last, g, with_grad=with_grad)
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
        grads = np.zeros((n_env, k, self._n))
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
                grads[e, j] = grad
                psi[e, j] = psis[-1]
                h[e, j] = psis[0]
        del f
        return Rows(a, c, norm, psi, grads), h

    def constraints(self, x: FloatArray, context: SafetyContext) -> ConstraintSet:
        """The robust HOCBF rows at one state ``(n,)`` (leading axis of size 1).

        Public so that the verifier and tests can inspect exactly what the QP sees.
        """
        xs = np.asarray(x, dtype=np.float64).reshape(1, -1)
        if xs.shape[1] != self._n or not np.isfinite(xs).all():
            raise InvalidInputError(f"CBFFilter.constraints: need a finite state of size {self._n}")
        specs = pack_specs([context.specs])
        est = self._in_use(context.disturbance)
        d, gamma, _ = self._disturbance(est, 1)
        row_bound = self._row_bounds(est, 1)
        rows, h, _ = self._rows(xs, specs, d, [context.specs], with_grad=row_bound is not None)
        gam = self._effective_gamma(gamma)
        b = self._margin(rows, gam, row_bound) - rows.c
        a, b, _ = self._lagged_rows(rows.a, b, est, 1)
        o = specs.order
        return ConstraintSet(a[:, o], b[:, o], h[:, o], rows.psi_last[:, o], rows.grad_norm[:, o], self.relative_degree)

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
        est = self._in_use(est)
        d, gamma, d_reason = self._disturbance(est, n_env)
        row_bound = self._row_bounds(est, n_env)
        rows, h, finite = self._rows(x, specs, d, spec_lists, with_grad=row_bound is not None)
        if self.robust and cfg.use_dob:
            gam = np.where(np.isfinite(gamma), gamma, cfg.gamma_cap)
            # With no specs there is nothing for an unbounded disturbance to break.
            bad_gamma = ~np.isfinite(gam) & (k > 0)
            if row_bound is None:
                b = rows.grad_norm * np.where(bad_gamma, 0.0, gam)[:, None] - rows.c
            else:
                b = self._margin(rows, np.where(bad_gamma, 0.0, gam), row_bound) - rows.c
            ok = ok_in & finite & ~bad_gamma
        else:
            bad_gamma = None
            b = -rows.c
            ok = ok_in & finite
        a_use, b, bad_lag = self._lagged_rows(rows.a, b, est, n_env)
        if bad_lag is not None:
            ok = ok & ~bad_lag
        any_fb = not _ALL(ok)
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
            u, feasible, iterations = self._osqp.solve(u0, an, bn, const)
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
            if bad_lag is not None:
                for i in np.flatnonzero(bad_lag):
                    reasons[i] = reasons[i] or "non-finite lagged input ū in the disturbance estimate"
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
        asked = ua
        if self.config.circulation is not None and self.config.use_cbf:
            ua = self._circulate(xa[None, :], ua[None, :], self._pack(context.specs))[0]
        fused = self._fused
        if fused is not None:
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                fast = fused.step(xa, ua, context, self.observer)
            if fast is not None:
                return fast if ua is asked else dataclasses.replace(fast, u_nominal=asked)
        specs = self._pack(context.specs)
        res = self._core(xa[None, :], ua[None, :], specs, context.disturbance, [context.specs])
        out = res.result(0)
        return out if ua is asked else dataclasses.replace(out, u_nominal=asked)

    def _circulate(self, x: FloatArray, u: FloatArray, specs: SpecBatch) -> FloatArray:
        """The QP's reference after the deadlock escape (only finite rows are shaped; the rest pass on)."""
        cfg = self.config.circulation
        assert cfg is not None
        ok = _ALL(np.isfinite(x), axis=1) & _ALL(np.isfinite(u), axis=1)
        if not ok.any():
            return u
        shaped, engaged = circulate(
            self.model,
            cfg,
            x[ok],
            u[ok],
            specs if ok.all() else SpecBatch(specs.data[ok], specs.num_circles, specs.order),
            robot_radius=self.robot_radius,
            position_indices=self._pidx,
            heading_index=self.config.heading_index,
        )
        if not engaged.any():
            return u
        out = np.array(u, dtype=np.float64, copy=True)
        out[ok] = shaped
        return out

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
                disturbance = stack_estimates([c.disturbance for c in contexts], self._n)
        if packed.num_envs != xa.shape[0]:
            raise InvalidInputError(f"filter_batch: {packed.num_envs} spec sets for {xa.shape[0]} states")
        if self.config.circulation is None or not self.config.use_cbf:
            return self._core(xa, ua, packed, disturbance, spec_lists)
        shaped = self._circulate(xa, ua, packed)
        res = self._core(xa, shaped, packed, disturbance, spec_lists)
        return res if shaped is ua else dataclasses.replace(res, u_nominal=ua)


def _rowdot(a: FloatArray, u: FloatArray) -> FloatArray:
    """``a[e, k]·u[e]`` for rows ``(N, K, m)`` and actions ``(N, m)``."""
    if a.shape[2] == 2:
        return a[..., 0] * u[:, 0:1] + a[..., 1] * u[:, 1:2]
    return np.matmul(a, u[:, :, None])[..., 0]
