"""The fused single-environment path: HOCBF rows and the exact 2-control QP in plain floats.

For one environment the vectorised kernels of :mod:`resdob.safety.hocbf` and
:mod:`resdob.safety.qp` spend most of their time in numpy's per-call overhead
(about 100 calls on arrays of 12 numbers). This module computes the same
quantities in plain Python floats:

* :func:`fused_rows` walks the specs once and, per spec, forms the
  coefficients ``q`` of ``∂ψ_{m−1}/∂x`` in the basis rows ``B`` (the closed form
  of :func:`resdob.safety.hocbf.analytic_rows`), then ``c``, ``a`` and
  ``‖∂ψ_{m−1}/∂x‖`` from one per-step product ``B·[F | G | Bᵀ]``, the robust
  right-hand side, the row normalisation of
  :func:`resdob.safety.qp.normalise_rows` and the residual at ``u₀``;
* :func:`solve_exact_2d` solves the filter QP for 2 controls by the same stages
  as :func:`resdob.safety.qp.solve_exact` (nominal, projection onto the most
  violated row, closest feasible vertex with a violated row), with the same
  tolerances, and returns ``None`` when the hard problem is infeasible so the
  caller can take the slack-aware reference solver;
* :func:`spec_barriers` gives ``h`` alone (for PPO-Lag).

The filter uses this path only when it is exact and the data are ordinary
(finite, every row controllable, the hard QP feasible, core spec types);
everything else goes to the vectorised reference path, so the semantics cannot
drift apart. The property tests check that both paths and OSQP agree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from resdob.core import Circle, HalfPlane, InvalidInputError, MovingCircle, SafetySpec

__all__ = ["fused_rows", "solve_exact_2d", "spec_barriers"]

_DIST_EPS = 1e-9  # as resdob.safety.barriers
_DET_EPS = 1e-12  # as resdob.safety.qp
_BIG = 1e12  # right-hand sides are clamped to ±BIG, as normalise_rows does


def fused_rows(
    specs: Sequence[SafetySpec],
    order: int,
    alphas: Sequence[float],
    y: tuple[float, float],
    y_dot: tuple[float, float],
    robot_radius: float,
    bw: Sequence[Sequence[float]],
    gamma: float,
    sq: tuple[float, float],
    u0: tuple[float, float],
) -> tuple[list[float], list[float], float] | None:
    """Normalised robust HOCBF rows of one state, in one pass over the specs.

    Per spec: the coefficients ``q`` of ``∂ψ_{m−1}/∂x`` in the basis rows ``B``
    (``q = n`` for ``m = 1``; ``q = (H r + α₁ n, n)`` for ``m = 2``, with
    ``r = ẏ − v_o`` and ``H = (I − n nᵀ)/d``, zero for walls), then ``c = c₀ + q·(B F)``, ``a = q·(B G)``,
    ``‖∂ψ_{m−1}/∂x‖ = √(qᵀ (B Bᵀ) q)`` (the same Gram form as
    :func:`resdob.safety.hocbf.analytic_rows`), ``b = ‖·‖γ − c``, the row
    normalisation of :func:`resdob.safety.qp.normalise_rows` and the residual at
    ``u₀`` (stage 0 of the solver).

    Args:
        specs: The context's specs, in the caller's order.
        order: Relative degree ``m`` (1 or 2).
        alphas: Class-K gains ``α_1 … α_m``.
        y: Barrier position (robot position or look-ahead point).
        y_dot: ``∂y/∂x · F_chain`` (only used for ``m = 2``).
        robot_radius: ``r_p``.
        bw: ``B·[F_last | G | Bᵀ]``, ``r × (3 + r)`` (``r = 2m``): the basis
            projections of the drift and input matrix, and the Gram matrix.
        gamma: Margin factor ``γ`` (0 for the non-robust methods).
        sq: ``√p``.
        u0: Nominal action.

    Returns:
        ``(rows, h, min residual)``: ``rows`` is flat, four numbers per spec:
        the normalised ``a_0, a_1, b`` and the residual ``a·u₀ − b``; ``None``
        when a row has non-finite data, cannot be changed by the input, or a
        spec is not exactly a core ``Circle``/``MovingCircle``/``HalfPlane``
        (the reference path decides those).

    Raises:
        InvalidInputError: For a relative degree other than 1 or 2.
    """
    yx, yy = y
    ydx, ydy = y_dot
    u0x, u0y = u0
    s0, s1 = sq
    unit = s0 == 1.0 and s1 == 1.0
    out: list[float] = []
    hs: list[float] = []
    put, put_h = out.extend, hs.append
    r_min = math.inf
    check = 0.0
    sqrt, hypot = math.sqrt, math.hypot
    big = _BIG
    eps = _DIST_EPS
    a1 = float(alphas[0])
    if order == 2:
        a2 = float(alphas[1])
        (
            (f0, g00, g01, m00, m01, m02, m03),
            (f1, g10, g11, _, m11, m12, m13),
            (f2, g20, g21, _, _, m22, m23),
            (f3, g30, g31, _, _, _, m33),
        ) = bw
        m01, m02, m03, m12, m13, m23 = 2 * m01, 2 * m02, 2 * m03, 2 * m12, 2 * m13, 2 * m23
        for s in specs:
            t = type(s)
            if t is HalfPlane:
                nx, ny = s.normal  # type: ignore[union-attr]
                h = nx * yx + ny * yy - (s.offset + robot_radius)  # type: ignore[union-attr]
                q0, q1 = a1 * nx, a1 * ny
                c = a2 * (nx * ydx + ny * ydy + a1 * h)
            elif t is MovingCircle or t is Circle:
                cx, cy = s.center  # type: ignore[union-attr]
                if t is MovingCircle:
                    vx, vy = s.velocity  # type: ignore[union-attr]
                else:
                    vx = vy = 0.0
                ex, ey = yx - cx, yy - cy
                d = sqrt(ex * ex + ey * ey)
                inv = 1.0 / (d if d > eps else eps)
                h = d - (s.radius + robot_radius)  # type: ignore[union-attr]
                nx, ny = ex * inv, ey * inv
                rx, ry = ydx - vx, ydy - vy
                nr = nx * rx + ny * ry
                q0 = (rx - nx * nr) * inv + a1 * nx
                q1 = (ry - ny * nr) * inv + a1 * ny
                # ψ_1 = n·r + α_1 h;  ∂ψ_1/∂t = −v_o·(H r + α_1 n) = −v_o·(q_0, q_1).
                c = a2 * (nr + a1 * h) - (vx * q0 + vy * q1)
            else:
                return None  # another spec type (or a subclass): the reference path decides
            put_h(h)
            # q = (q0, q1, n_x, n_y) in the basis (∂y/∂x rows, ∂ẏ/∂x rows).
            c += q0 * f0 + q1 * f1 + nx * f2 + ny * f3
            a0 = q0 * g00 + q1 * g10 + nx * g20 + ny * g30
            a1_ = q0 * g01 + q1 * g11 + nx * g21 + ny * g31
            n2 = (
                q0 * (m00 * q0 + m01 * q1 + m02 * nx + m03 * ny)
                + q1 * (m11 * q1 + m12 * nx + m13 * ny)
                + nx * (m22 * nx + m23 * ny)
                + m33 * ny * ny
            )
            check += c + n2  # a non-finite a shows up as NaN in the normalised row
            wn = hypot(a0, a1_) if unit else hypot(a0 / s0, a1_ / s1)
            if not wn > 1e-12:  # a row the input cannot change
                return None
            inv = 1.0 / wn
            an0, an1 = a0 * inv, a1_ * inv
            bn = ((sqrt(n2) * gamma - c) if (gamma and n2 > 0.0) else -c) * inv
            if bn > big:
                bn = big
            elif bn < -big:
                bn = -big
            r = an0 * u0x + an1 * u0y - bn
            if r < r_min:
                r_min = r
            put((an0, an1, bn, r))
    elif order == 1:
        (f0, g00, g01, m00, m01), (f1, g10, g11, _, m11) = bw
        m01 = 2 * m01
        for s in specs:
            t = type(s)
            if t is MovingCircle or t is Circle:
                cx, cy = s.center  # type: ignore[union-attr]
                ex, ey = yx - cx, yy - cy
                d = sqrt(ex * ex + ey * ey)
                inv = 1.0 / (d if d > eps else eps)
                h = d - (s.radius + robot_radius)  # type: ignore[union-attr]
                nx, ny = ex * inv, ey * inv
                if t is MovingCircle:
                    vx, vy = s.velocity  # type: ignore[union-attr]
                    c = a1 * h - (nx * vx + ny * vy)
                else:
                    c = a1 * h
            elif t is HalfPlane:
                nx, ny = s.normal  # type: ignore[union-attr]
                h = nx * yx + ny * yy - (s.offset + robot_radius)  # type: ignore[union-attr]
                c = a1 * h
            else:
                return None  # another spec type (or a subclass): the reference path decides
            put_h(h)
            c += nx * f0 + ny * f1
            a0 = nx * g00 + ny * g10
            a1_ = nx * g01 + ny * g11
            n2 = nx * (m00 * nx + m01 * ny) + m11 * ny * ny
            check += c + n2  # a non-finite a shows up as NaN in the normalised row
            wn = hypot(a0, a1_) if unit else hypot(a0 / s0, a1_ / s1)
            if not wn > 1e-12:
                return None
            inv = 1.0 / wn
            an0, an1 = a0 * inv, a1_ * inv
            bn = ((sqrt(n2) * gamma - c) if (gamma and n2 > 0.0) else -c) * inv
            if bn > big:
                bn = big
            elif bn < -big:
                bn = -big
            r = an0 * u0x + an1 * u0y - bn
            if r < r_min:
                r_min = r
            put((an0, an1, bn, r))
    else:
        raise InvalidInputError(f"fused_rows: relative degree {order} needs the symbolic path")
    if not (math.isfinite(check) and math.isfinite(sum(out))):
        return None
    return out, hs, r_min


def spec_barriers(specs: Sequence[SafetySpec], y: tuple[float, float], robot_radius: float) -> list[float] | None:
    """``h`` of every spec at barrier position ``y`` (time 0), as floats.

    ``None`` when a spec is not exactly one of the core types (a subclass, or
    something else): :func:`resdob.safety.barriers.barrier` handles those.
    """
    yx, yy = y
    out: list[float] = []
    for s in specs:
        t = type(s)
        if t is MovingCircle or t is Circle:
            cx, cy = s.center  # type: ignore[union-attr]
            ex, ey = yx - cx, yy - cy
            out.append(math.sqrt(ex * ex + ey * ey) - (s.radius + robot_radius))  # type: ignore[union-attr]
        elif t is HalfPlane:
            nx, ny = s.normal  # type: ignore[union-attr]
            out.append(nx * yx + ny * yy - (s.offset + robot_radius))  # type: ignore[union-attr]
        else:
            return None
    return out


def solve_exact_2d(
    u0: tuple[float, float],
    ax: Sequence[float],
    ay: Sequence[float],
    b: Sequence[float],
    sq: tuple[float, float],
    lower: tuple[float, float],
    upper: tuple[float, float],
    tol: float,
) -> tuple[float, float, int] | None:
    """The hard filter QP for one environment and 2 controls, in floats.

    Same problem, stages and tolerances as :func:`resdob.safety.qp.solve_exact`
    (whose docstring has the argument): rows ``ax·u₀ + ay·u₁ ≥ b`` normalised to
    unit norm in ``w = √p·u`` space (:func:`resdob.safety.qp.normalise_rows`),
    every row enabled.

    Args:
        u0: Nominal action.
        ax, ay, b: Normalised rows in ``u`` space, ``K`` each.
        sq: ``√p`` (square roots of the QP weights).
        lower, upper: Control bounds.
        tol: Feasibility tolerance in ``w`` units.

    Returns:
        ``(u_0, u_1, stage)`` with stage 0 (nominal), 1 (one projection) or 2
        (vertex), or ``None`` when the hard problem has no solution (the slack
        is needed: use the reference solver).
    """
    u0x, u0y = u0
    lo0, lo1 = lower
    hi0, hi1 = upper
    ntol = -tol
    # Stage 0 in u space, exactly as the reference.
    if lo0 <= u0x <= hi0 and lo1 <= u0y <= hi1:
        for a_, c_, b_ in zip(ax, ay, b):
            if a_ * u0x + c_ * u0y - b_ < ntol:
                break
        else:
            return u0x, u0y, 0
    s0, s1 = sq
    # w space: unit rows, the four box rows appended (wx ≥ lo, −wx ≥ −hi, …).
    if s0 == 1.0 and s1 == 1.0:
        wax = [*ax, 1.0, -1.0, 0.0, 0.0]
        way = [*ay, 0.0, 0.0, 1.0, -1.0]
    else:
        wax = [a / s0 for a in ax] + [1.0, -1.0, 0.0, 0.0]
        way = [a / s1 for a in ay] + [0.0, 0.0, 1.0, -1.0]
    wb = [*b, lo0 * s0, -(hi0 * s0), lo1 * s1, -(hi1 * s1)]
    w0x, w0y = u0x * s0, u0y * s1
    rows = list(zip(wax, way, wb))
    r0 = [a_ * w0x + c_ * w0y - b_ for a_, c_, b_ in rows]
    top = min(range(len(r0)), key=r0.__getitem__)
    rt = r0[top]
    if rt >= ntol:  # nothing violated in w space (rounding): the nominal, clipped
        wx, wy, stage = w0x, w0y, 1
    else:
        # Stage 1: only the projection onto the most violated row can be optimal.
        px, py = w0x - wax[top] * rt, w0y - way[top] * rt
        for a_, c_, b_ in rows:
            if px * a_ + py * c_ - b_ < ntol:
                break
        else:
            return _clip_w(px, py, s0, s1, lo0, lo1, hi0, hi1, 1)
        # Stage 2: the closest feasible vertex of two rows, one of them violated at w0.
        viol = [r < ntol for r in r0]
        best = math.inf
        wx = wy = math.nan
        n_rows = len(rows)
        for i in range(n_rows):
            if not viol[i]:
                continue
            axi, ayi, bi = rows[i]
            for j in range(n_rows):
                if j == i or (viol[j] and j < i):
                    continue
                axj, ayj, bj = rows[j]
                # The reference's formulas for the pair (min(i, j), max(i, j)).
                if i < j:
                    det = axi * ayj - ayi * axj
                    if abs(det) <= _DET_EPS:
                        continue
                    vx = (bi * ayj - bj * ayi) / det
                    vy = (axi * bj - axj * bi) / det
                else:
                    det = axj * ayi - ayj * axi
                    if abs(det) <= _DET_EPS:
                        continue
                    vx = (bj * ayi - bi * ayj) / det
                    vy = (axj * bi - axi * bj) / det
                dx, dy = vx - w0x, vy - w0y
                dist = dx * dx + dy * dy
                if dist >= best:
                    continue
                for a_, c_, b_ in rows:
                    if vx * a_ + vy * c_ - b_ < ntol:
                        break
                else:
                    best, wx, wy = dist, vx, vy
        if best == math.inf:
            return None
        stage = 2
    return _clip_w(wx, wy, s0, s1, lo0, lo1, hi0, hi1, stage)


def _clip_w(
    wx: float, wy: float, s0: float, s1: float, lo0: float, lo1: float, hi0: float, hi1: float, stage: int
) -> tuple[float, float, int]:
    ux, uy = wx / s0, wy / s1
    ux = hi0 if ux > hi0 else (lo0 if ux < lo0 else ux)
    uy = hi1 if uy > hi1 else (lo1 if uy < lo1 else uy)
    return ux, uy, stage
