"""The fused single-environment filter step: :meth:`resdob.safety.CBFFilter.filter` in plain floats.

:class:`FusedStep` is the float path the filter takes for one environment
whenever it applies (2 controls, exact solver or no CBF, relative degree 1–2,
ordinary data): the same rows as :func:`resdob.safety.hocbf.analytic_rows`
and the same exact QP as :func:`resdob.safety.qp.solve_exact`, through the
float kernels of :mod:`resdob.safety.fast`. Any step it cannot take (it
returns ``None``) goes to the vectorised reference path, so the semantics
cannot drift apart; tests/safety/test_fast_path.py checks that both paths agree.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from resdob.core import (
    ControlAffineModel,
    DisturbanceObserver,
    FilterResult,
    FloatArray,
    ResidualModel,
    SafetyContext,
)
from resdob.safety.config import FilterConfig
from resdob.safety.fast import fused_rows, solve_exact_2d, spec_barriers

__all__ = ["FusedStep"]

_F64 = np.dtype(np.float64)


class FusedStep:
    """The filter's float path for one environment, with its scratch buffers.

    Built by :class:`resdob.safety.CBFFilter` from its own resolved settings
    (see :meth:`applies` for when). Keeps small scratch buffers, so one
    instance must not be called from two threads at once.
    """

    def __init__(
        self,
        model: ControlAffineModel,
        config: FilterConfig,
        *,
        residual: ResidualModel | None,
        residual_jacobian: Any,
        robust: bool,
        order: int,
        alphas: tuple[float, ...],
        robot_radius: float,
        position_indices: tuple[int, int],
        weights: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        far_lower: FloatArray,
        far_upper: FloatArray,
    ) -> None:
        self.config = config
        self._model = model
        self._residual = residual
        self._res_jac = residual_jacobian
        self._robust = robust
        self._order = order
        self._alphas = alphas
        self._robot_radius = robot_radius
        self._pidx = position_indices
        n = self._n = model.state_dim
        i0, i1 = position_indices
        r = 2 * max(order, 1)
        # The r basis rows B (∂y/∂x, then ∂ẏ/∂x) and W = [F_last | G | Bᵀ], so that one
        # product B·W gives both B·[F_last | G] and the Gram matrix B·Bᵀ.
        basis = np.zeros((r, n))
        basis[0, i0] = 1.0
        basis[1, i1] = 1.0
        self._basis = basis
        self._w = np.zeros((n, 3 + r))
        sq = np.sqrt(weights)
        self._sq_t = (float(sq[0]), float(sq[1]))
        self._lo_t = (float(lower[0]), float(lower[1]))
        self._hi_t = (float(upper[0]), float(upper[1]))
        self._far_t = (float(far_lower[0]), float(far_lower[1]), float(far_upper[0]), float(far_upper[1]))

    @staticmethod
    def applies(
        config: FilterConfig, control_dim: int, solver: str, order: int, position_indices: tuple[int, int]
    ) -> bool:
        """Whether a filter with these settings may take the fused path.

        Eligible: 2 controls, and either no CBF (PPO-Lag) or the exact solver
        with relative degree 1 or 2 (the analytic rows). Anything else, and any
        step with unusual data, takes the reference path.
        """
        look = config.lookahead > 0
        return (
            bool(config.fast_path)
            and control_dim == 2
            and (not config.use_cbf or (solver == "exact" and order in (1, 2)))
            and not (look and config.heading_index in position_indices)
        )

    def step(
        self, xa: FloatArray, ua: FloatArray, context: SafetyContext, observer: DisturbanceObserver | None
    ) -> FilterResult | None:
        """One filter step for ``x`` ``(n,)`` and ``u`` ``(2,)``; ``None`` hands the step to the reference path.

        Agrees with the filter's vectorised reference path (tests: 1e-9 on the
        action, same feasibility and active set); it returns ``None`` for
        non-finite data, an observer fault, an uncontrollable row or an
        infeasible hard QP, which the reference path handles. ``observer``
        supplies the estimate when the context carries none.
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
            hs0 = spec_barriers(specs, (yx, yy), self._robot_radius)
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
        dist = self._estimate(context, observer)
        if dist is None:
            return None
        d, gam = dist
        n = self._n
        order = self._order
        model = self._model
        f = _as(model.f(xa), (n,))
        g = _as(model.g(xa), (n, 2))
        jf = _as(model.jac_f(xa), (n, n)) if order == 2 else None
        res = self._residual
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
            self._alphas,
            (yx, yy),
            (fcx, fcy),
            self._robot_radius,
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

    def _estimate(
        self, context: SafetyContext, observer: DisturbanceObserver | None
    ) -> tuple[FloatArray | None, float] | None:
        """``(d̂ or None, γ used in the margin)``, or ``None`` when the reference path must decide."""
        cfg = self.config
        if not cfg.use_dob:
            return None, 0.0
        est = context.disturbance
        if est is None and observer is not None:
            est = observer.estimate
        if est is None or est.fault is not None or est.input_state is not None or est.row_bound is not None:
            return None  # the lag-aware rows and per-row margins are written on the reference path only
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
        if not self._robust:
            return d, 0.0
        if gamma == math.inf:
            gamma = cfg.gamma_cap
            if not math.isfinite(gamma):
                return None
        return d, gamma


def _as(v: Any, shape: tuple[int, ...]) -> FloatArray:
    """``v`` as a float64 array of ``shape`` (no copy when it already is one)."""
    if type(v) is np.ndarray and v.dtype is _F64 and v.shape == shape:
        return v
    return np.asarray(v, dtype=np.float64).reshape(shape)
