"""The filter's QP, solved exactly for 1–2 controls or by OSQP for any size.

The problem (per environment) is

    min_{u, s}  ½ (u − u₀)ᵀ P (u − u₀) + ρ·s + ½ s²
    s.t.        a_i·u + s ≥ b_i   (barrier rows i = 1…K),   s ≥ 0,   lo ≤ u ≤ hi,

with ``P = diag(p)``, rows scaled to unit norm in ``w = √p·u`` space
(:func:`normalise_rows`, so ``s`` is a distance in weighted control space), and a
single shared slack ``s`` whose *linear* weight ``ρ`` is large (the ``½ s²`` only
makes the problem strictly convex for OSQP). The linear penalty is exact: when
the hard problem (``s = 0``) is feasible its solution is returned unchanged, and
when it is not, ``s`` is the smallest uniform relaxation that makes it feasible —
whenever ``ρ`` exceeds the sum of the barrier multipliers, which the filter's
``ρ = 100`` on unit rows does except on slivers between nearly parallel rows.
The exact solver computes that lexicographic (``ρ → ∞``) solution directly:

Rows that hold on the whole box are dropped after step 0 (they hold strictly at the
optimum, which lies in the box, so neither the optimum nor the slack depends on them);
for fewer than 8 such environments only before the slack LP, where it always pays.

1. hard QP by enumeration: ``u₀`` if feasible; else the projection onto the most
   violated row if it is feasible (then it is optimal: no feasible point is
   closer than the largest violation of a unit row); else the closest feasible
   vertex of two rows, one of them violated at ``u₀`` (the optimum of a 2-D QP
   with no feasible single projection is such a vertex);
2. if none is feasible, the LP ``min s`` by enumerating the epigraph's vertices
   (:func:`_min_slack_2d`), and then step 1 with ``b − s*``.

All of it is vectorised over environments, and only the environments that
need a later stage pay for it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from resdob.core import FloatArray, InvalidInputError

__all__ = ["ExactSolution", "OsqpBatch", "OsqpQP", "normalise_rows", "solve_exact"]

_ROW_EPS = 1e-12
_DET_EPS = 1e-12
_OSQP_INF = 1e30
_ALL = np.logical_and.reduce
_BIG = 1e12
_PRUNE_MIN_ENVS = 8  # solve_exact drops box-satisfied rows when this many envs need stage 1+


@dataclass(frozen=True)
class ExactSolution:
    """Output of :func:`solve_exact` for ``N`` environments.

    Attributes:
        u: Solution, ``(N, m)``.
        slack: ``s*`` (0 where the hard problem is feasible), ``(N,)``.
        feasible: Hard problem feasible, ``(N,)``.
        stage: Deepest stage used (0: ``u₀``, 1: single projection, 2: vertex, 3: LP), ``(N,)``.
    """

    u: FloatArray
    slack: FloatArray
    feasible: np.ndarray
    stage: np.ndarray


def _pairs(m_rows: int) -> tuple[np.ndarray, np.ndarray]:
    key = (m_rows, 2)
    if key not in _COMBO_CACHE:
        _COMBO_CACHE[key] = np.array(list(itertools.combinations(range(m_rows), 2)), dtype=np.intp).reshape(-1, 2)
    ij = _COMBO_CACHE[key]
    return ij[:, 0], ij[:, 1]


_COMBO_CACHE: dict[tuple[int, int], np.ndarray] = {}


def _combos(m_rows: int, k: int) -> np.ndarray:
    key = (m_rows, k)
    if key not in _COMBO_CACHE:
        _COMBO_CACHE[key] = np.array(list(itertools.combinations(range(m_rows), k)), dtype=np.intp).reshape(-1, k)
    return _COMBO_CACHE[key]


def _hard_qp_2d(
    w0x: FloatArray, w0y: FloatArray, ax: FloatArray, ay: FloatArray, b: FloatArray, tol: float
) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """Stages 0–2 on unit rows ``ax·wx + ay·wy ≥ b`` (disabled rows: ``b = −∞``).

    Returns ``(wx, wy, found, stage)``.
    """
    n_env = w0x.shape[0]
    wx, wy = w0x.copy(), w0y.copy()
    stage = np.zeros(n_env, dtype=np.int8)
    r0 = ax * w0x[:, None] + ay * w0y[:, None] - b  # ≥ 0 is satisfied
    viol = r0 < -tol
    found = np.logical_not(viol.any(axis=1))
    todo = np.flatnonzero(~found)
    if todo.size == 0:
        return wx, wy, found, stage
    # Stage 1: every feasible point is at least max_i |r_i| from w0 (unit rows), so a
    # single projection can only be optimal onto the most violated row — check that one.
    ax1, ay1, b1, r1 = ax[todo], ay[todo], b[todo], r0[todo]
    top = r1.argmin(axis=1)
    idx = np.arange(todo.size)
    rt = r1[idx, top]
    px = w0x[todo] - ax1[idx, top] * rt
    py = w0y[todo] - ay1[idx, top] * rt
    res = px[:, None] * ax1 + py[:, None] * ay1 - b1
    has = (res >= -tol).all(axis=1)
    rows = todo[has]
    wx[rows] = px[has]
    wy[rows] = py[has]
    found[rows] = True
    stage[rows] = 1
    todo2 = todo[~has]
    if todo2.size == 0:
        return wx, wy, found, stage
    # Stage 2: vertices of two rows, at least one of them violated at w0.
    ii, jj = _pairs(ax.shape[1])
    ax2, ay2, b2, v2 = ax[todo2], ay[todo2], b[todo2], viol[todo2]
    axi, ayi, bi = ax2[:, ii], ay2[:, ii], b2[:, ii]
    axj, ayj, bj = ax2[:, jj], ay2[:, jj], b2[:, jj]
    det = axi * ayj - ayi * axj
    live = -0.5 * _OSQP_INF
    good = (np.abs(det) > _DET_EPS) & (v2[:, ii] | v2[:, jj]) & (bi > live) & (bj > live)
    sdet = np.where(good, det, 1.0)
    vx = np.where(good, (bi * ayj - bj * ayi) / sdet, 0.0)
    vy = np.where(good, (axi * bj - axj * bi) / sdet, 0.0)
    res2 = vx[:, :, None] * ax2[:, None, :] + vy[:, :, None] * ay2[:, None, :] - b2[:, None, :]
    ok2 = (res2 >= -tol).all(axis=2) & good
    has2 = ok2.any(axis=1)
    dx, dy = vx - w0x[todo2, None], vy - w0y[todo2, None]
    best2 = np.where(ok2, dx * dx + dy * dy, np.inf).argmin(axis=1)
    sel2 = np.flatnonzero(has2)
    rows2 = todo2[sel2]
    wx[rows2] = vx[sel2, best2[sel2]]
    wy[rows2] = vy[sel2, best2[sel2]]
    found[rows2] = True
    stage[rows2] = 2
    return wx, wy, found, stage


def _min_slack_2d(
    ax: FloatArray, ay: FloatArray, b: FloatArray, lower: FloatArray, upper: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``s* = min_{lo ≤ w ≤ hi} max_i (b_i − a_i·w)`` for 2-D ``w``, exactly.

    The minimiser is a vertex of the epigraph: a box corner, a point on a box
    edge where two rows are equally violated, or an interior point where three
    rows are. Every such candidate is generated and ``max_i (b_i − a_i·w)``
    evaluated there; the smallest is ``s*`` (every box point has a value ≥ ``s*``,
    and the minimiser is among the candidates). Returns ``(s*, wx*, wy*)``.
    """
    n_env, k = ax.shape
    lo0, lo1, hi0, hi1 = float(lower[0]), float(lower[1]), float(upper[0]), float(upper[1])
    cx = [np.broadcast_to(np.array([lo0, lo0, hi0, hi0]), (n_env, 4))]
    cy = [np.broadcast_to(np.array([lo1, hi1, lo1, hi1]), (n_env, 4))]
    fin = b > -0.5 * _OSQP_INF
    bb = b
    if k >= 2:
        ii, jj = _pairs(k)
        dax, day = ax[:, ii] - ax[:, jj], ay[:, ii] - ay[:, jj]
        db = np.where(fin[:, ii] & fin[:, jj], bb[:, ii] - bb[:, jj], 0.0)
        # Rows i, j equally violated where dax·wx + day·wy = db, on each box edge.
        for fixed_x, val in ((True, lo0), (True, hi0), (False, lo1), (False, hi1)):
            coef = day if fixed_x else dax
            ok = np.abs(coef) > _DET_EPS
            other = (db - (dax if fixed_x else day) * val) / np.where(ok, coef, 1.0)
            if fixed_x:
                cx.append(np.full_like(other, val))
                cy.append(np.where(ok, np.clip(other, lo1, hi1), lo1))
            else:
                cx.append(np.where(ok, np.clip(other, lo0, hi0), lo0))
                cy.append(np.full_like(other, val))
    if k >= 3:
        tri = _combos(k, 3)
        i, j, l = tri[:, 0], tri[:, 1], tri[:, 2]
        p1x, p1y, p2x, p2y = ax[:, i] - ax[:, l], ay[:, i] - ay[:, l], ax[:, j] - ax[:, l], ay[:, j] - ay[:, l]
        q1, q2 = bb[:, i] - bb[:, l], bb[:, j] - bb[:, l]
        det = p1x * p2y - p1y * p2x
        ok = (np.abs(det) > _DET_EPS) & fin[:, i] & fin[:, j] & fin[:, l]
        sdet = np.where(ok, det, 1.0)
        cx.append(np.where(ok, np.clip((q1 * p2y - q2 * p1y) / sdet, lo0, hi0), lo0))
        cy.append(np.where(ok, np.clip((p1x * q2 - p2x * q1) / sdet, lo1, hi1), lo1))
    allx, ally = np.concatenate(cx, axis=1), np.concatenate(cy, axis=1)  # (T, C), all in the box
    viol = bb[:, None, :] - (allx[:, :, None] * ax[:, None, :] + ally[:, :, None] * ay[:, None, :])
    s = viol.max(axis=2)
    best = s.argmin(axis=1)
    idx = np.arange(n_env)
    return np.maximum(s[idx, best], 0.0), allx[idx, best], ally[idx, best]


def _box_relevant_rows(
    ax: FloatArray, ay: FloatArray, b: FloatArray, lower: FloatArray, upper: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The rows ``a·w ≥ b`` that some point of the box violates, packed to the left.

    A row satisfied on the whole box (``b ≤ min_box a·w``) is never the largest
    violation where the slack is positive and never binds in the relaxed QP, so the
    slack LP and the relaxed QP are unchanged without it. Rows are kept with a
    ``10⁻⁶`` margin; the others become disabled padding (``a = 0``, ``b = −∞``).
    """
    lo0, lo1, hi0, hi1 = float(lower[0]), float(lower[1]), float(upper[0]), float(upper[1])
    reach = b - (np.minimum(ax * lo0, ax * hi0) + np.minimum(ay * lo1, ay * hi1))
    rel = (reach > -1e-6) & (b > -0.5 * _OSQP_INF)
    kk = max(int(rel.sum(axis=1).max(initial=0)), 1)
    if kk >= ax.shape[1]:
        return ax, ay, b
    order = np.argsort(~rel, axis=1, kind="stable")[:, :kk]
    keep = np.take_along_axis(rel, order, axis=1)
    return (
        np.where(keep, np.take_along_axis(ax, order, axis=1), 0.0),
        np.where(keep, np.take_along_axis(ay, order, axis=1), 0.0),
        np.where(keep, np.take_along_axis(b, order, axis=1), -_OSQP_INF),
    )


def _solve_1d(
    w0: FloatArray, a: FloatArray, b: FloatArray, lo: float, hi: float, tol: float
) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
    """One control: unit rows are ``±w ≥ b``; an interval, or the least-violating point."""
    fin = b > -0.5 * _OSQP_INF
    pos = fin & (a > 0)
    neg = fin & (a < 0)
    lower = np.maximum(np.where(pos, b, -np.inf).max(axis=1, initial=-np.inf), lo)
    upper = np.minimum(np.where(neg, -b, np.inf).min(axis=1, initial=np.inf), hi)
    found = lower <= upper + tol
    w = np.clip(w0, lower, np.maximum(upper, lower))
    stage = np.where(w == w0, 0, 1).astype(np.int8)
    # Infeasible: minimise max(B⁺ − w, B⁻ + w) over the box, B± the largest b of each sign.
    bp = np.where(pos, b, -_OSQP_INF).max(axis=1, initial=-_OSQP_INF)
    bm = np.where(neg, b, -_OSQP_INF).max(axis=1, initial=-_OSQP_INF)
    both = (bp > -0.5 * _OSQP_INF) & (bm > -0.5 * _OSQP_INF)
    w_lp = np.where(both, 0.5 * (bp - bm), np.where(bp > -0.5 * _OSQP_INF, hi, lo))
    w_lp = np.clip(w_lp, lo, hi)
    s = np.maximum(np.maximum(bp - w_lp, bm + w_lp), 0.0)
    w = np.where(found, w, w_lp)
    slack = np.where(found, 0.0, s)
    stage = np.where(found, stage, 3).astype(np.int8)
    return w, slack, found, stage


def normalise_rows(a: FloatArray, b: FloatArray, weights: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Scale each row so that it has unit norm in ``w = √p·u`` space.

    Both solvers work on these rows, so the shared slack is measured in the same
    units for every constraint (a distance in weighted control space) and the
    exact-penalty weight does not depend on how steep a barrier is. Rows with
    ``a ≈ 0`` cannot be changed by ``u``: they are disabled (``b = −∞``) and their
    violation ``max(b, 0)`` is returned separately.

    Right-hand sides are clamped to ``±10¹²`` (a row below that never binds, a row
    above it stays violated), so that no later product overflows.

    Returns:
        ``(a_n, b_n, const_violation)`` with shapes ``(N, K, m)``, ``(N, K)``, ``(N,)``.
    """
    aw = a if _ALL(weights == 1.0) else a / np.sqrt(weights)
    if a.shape[2] == 2:
        a0, a1 = aw[..., 0], aw[..., 1]
        norm = np.sqrt(a0 * a0 + a1 * a1)
        if not _ALL(norm < 1e300, axis=None):  # overflow (or NaN) somewhere: hypot does not overflow
            norm = np.hypot(a0, a1)
    else:
        scale = np.maximum(np.abs(aw).max(axis=2), _ROW_EPS)
        norm = scale * np.sqrt(((aw / scale[..., None]) ** 2).sum(axis=2))
    valid = norm > _ROW_EPS
    if _ALL(valid, axis=None):  # the common case
        inv = 1.0 / norm
        return a * inv[..., None], np.minimum(np.maximum(b * inv, -_BIG), _BIG), np.zeros(a.shape[0])
    inv = np.where(valid, 1.0 / np.where(valid, norm, 1.0), 0.0)
    an = a * inv[..., None]
    # Beyond ±BIG (a distance in weighted control units) a row is either hopeless or
    # irrelevant; clamping keeps every later product finite.
    bn = np.where(valid, np.clip(b * inv, -_BIG, _BIG), -_OSQP_INF)
    const = np.where(valid, 0.0, np.clip(b, 0.0, _BIG)).max(axis=1, initial=0.0)
    return an, bn, const


def solve_exact(
    u0: FloatArray,
    a: FloatArray,
    b: FloatArray,
    weights: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    *,
    tol: float = 1e-9,
) -> ExactSolution:
    """Solve the filter QP exactly for ``N`` environments with ``m ∈ {1, 2}`` controls.

    Args:
        u0: Nominal actions, ``(N, m)`` (need not be inside the bounds).
        a: Barrier rows, normalised by :func:`normalise_rows`, ``(N, K, m)``.
        b: Their right-hand sides ``(N, K)`` (constraint ``a·u ≥ b``; ``−∞`` disables a row).
        weights: Diagonal of ``P``, ``(m,)``, all > 0.
        lower, upper: Control bounds, ``(m,)``.
        tol: Feasibility tolerance in ``w = √p·u`` units.
    """
    n_env, _, m = a.shape
    if m not in (1, 2):
        raise InvalidInputError(f"solve_exact handles 1 or 2 controls, got {m}")
    # Stage 0 first, cheaply and in u space (a·u = (a/√p)·(√p·u), and the rows are unit in
    # w space, so r0 is already a w-space distance): nominal in the box, no row violated.
    if m == 2:
        r0 = a[..., 0] * u0[:, 0:1] + a[..., 1] * u0[:, 1:2] - b
    else:
        r0 = a[..., 0] * u0[:, 0:1] - b
    ok0 = (np.minimum.reduce(r0, axis=1, initial=np.inf) >= -tol) & _ALL((u0 >= lower) & (u0 <= upper), axis=1)
    if _ALL(ok0):
        return ExactSolution(
            u=np.array(u0, dtype=np.float64),
            slack=np.zeros(n_env),
            feasible=np.ones(n_env, dtype=bool),
            stage=np.zeros(n_env, dtype=np.int8),
        )
    sq = np.sqrt(weights)
    lo_w, hi_w = lower * sq, upper * sq
    b = np.maximum(b, -_OSQP_INF)  # −∞ (disabled) → a finite sentinel, so no inf·0 arises
    if m == 1:
        w, slack, found, stage = _solve_1d(u0[:, 0] * sq[0], a[..., 0] / sq[0], b, lo_w[0], hi_w[0], tol)
        u1 = np.clip(w[:, None] / sq, lower, upper)
        u1[ok0] = u0[ok0]  # bit-identical to the stage-0 answer, whatever the batch
        stage[ok0] = 0
        return ExactSolution(u1, slack, found, stage)
    w0x, w0y = u0[:, 0] * sq[0], u0[:, 1] * sq[1]
    ax, ay = a[..., 0] / sq[0], a[..., 1] / sq[1]  # unit rows in w space
    u = np.array(u0, dtype=np.float64)
    slack = np.zeros(n_env)
    found = np.ones(n_env, dtype=bool)
    stage = np.zeros(n_env, dtype=np.int8)
    rest = np.flatnonzero(~ok0)
    n_r = rest.size
    w0x, w0y = w0x[rest], w0y[rest]
    # Rows satisfied on the whole box hold strictly at the optimum (which is in the box),
    # so they change neither the optimum nor the slack: drop them (K rows → a few). Worth
    # its dozen numpy calls only when enough environments reach the later stages.
    if n_r >= _PRUNE_MIN_ENVS:
        ax, ay, b = _box_relevant_rows(ax[rest], ay[rest], b[rest], lo_w, hi_w)
    else:
        ax, ay, b = ax[rest], ay[rest], b[rest]
    # Box rows: wx ≥ lo, −wx ≥ −hi, wy ≥ lo, −wy ≥ −hi.
    ones, zeros = np.ones((n_r, 1)), np.zeros((n_r, 1))
    bax = np.concatenate([ax, ones, -ones, zeros, zeros], axis=1)
    bay = np.concatenate([ay, zeros, zeros, ones, -ones], axis=1)
    box_b = np.array([lo_w[0], -hi_w[0], lo_w[1], -hi_w[1]])
    bb = np.concatenate([b, np.repeat(box_b[None, :], n_r, axis=0)], axis=1)
    wx, wy, fnd, stg = _hard_qp_2d(w0x, w0y, bax, bay, bb, tol)
    slk = np.zeros(n_r)
    infeasible = np.flatnonzero(~fnd)
    if infeasible.size:
        # With the box-relevant rows only, the vertex enumeration is k³, not K³.
        cax, cay, cb = ax[infeasible], ay[infeasible], b[infeasible]
        if n_r < _PRUNE_MIN_ENVS:
            cax, cay, cb = _box_relevant_rows(cax, cay, cb, lo_w, hi_w)
        s_star, lpx, lpy = _min_slack_2d(cax, cay, cb, lo_w, hi_w)
        n_i = infeasible.size
        ones_i, zeros_i = np.ones((n_i, 1)), np.zeros((n_i, 1))
        qx, qy, found2, _ = _hard_qp_2d(
            w0x[infeasible],
            w0y[infeasible],
            np.concatenate([cax, ones_i, -ones_i, zeros_i, zeros_i], axis=1),
            np.concatenate([cay, zeros_i, zeros_i, ones_i, -ones_i], axis=1),
            np.concatenate([cb - s_star[:, None], np.repeat(box_b[None, :], n_i, axis=0)], axis=1),
            1e3 * tol,
        )
        wx[infeasible] = np.where(found2, qx, lpx)
        wy[infeasible] = np.where(found2, qy, lpy)
        slk[infeasible] = s_star
        stg[infeasible] = 3
    u[rest, 0] = np.minimum(np.maximum(wx / sq[0], lower[0]), upper[0])
    u[rest, 1] = np.minimum(np.maximum(wy / sq[1], lower[1]), upper[1])
    slack[rest] = slk
    found[rest] = fnd
    stage[rest] = np.maximum(stg, 1)
    return ExactSolution(u=u, slack=slack, feasible=found, stage=stage)


class OsqpQP:
    """One OSQP problem of fixed size, set up once and warm-started with ``update``.

    Variables ``z = (u, s)``; rows: ``capacity`` barrier rows ``[a_i, 1]·z ≥ b_i``
    (unused rows get ``l = −∞``), ``s ≥ 0``, and the box on ``u``.
    """

    def __init__(
        self,
        weights: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        *,
        capacity: int,
        slack_weight: float,
        eps_abs: float,
        eps_rel: float,
        max_iter: int,
        polish: bool,
    ) -> None:
        import osqp

        m = int(weights.shape[0])
        self.m = m
        self.capacity = max(int(capacity), 1)
        self.weights = np.asarray(weights, dtype=np.float64)
        self.slack_weight = float(slack_weight)
        cap = self.capacity
        n_rows = cap + 1 + m
        indptr = [0]
        indices: list[int] = []
        for j in range(m):
            indices.extend(range(cap))
            indices.append(cap + 1 + j)
            indptr.append(len(indices))
        indices.extend(range(cap))
        indices.append(cap)
        indptr.append(len(indices))
        self._ax = np.ones(len(indices))
        a_mat = sp.csc_matrix((self._ax.copy(), np.asarray(indices), np.asarray(indptr)), shape=(n_rows, m + 1))
        p_mat = sp.csc_matrix(
            (np.concatenate([self.weights, [1.0]]), np.arange(m + 1), np.arange(m + 2)), shape=(m + 1, m + 1)
        )
        self._l = np.concatenate([np.full(cap, -_OSQP_INF), [0.0], np.asarray(lower, dtype=np.float64)])
        self._u = np.concatenate([np.full(cap, _OSQP_INF), [_OSQP_INF], np.asarray(upper, dtype=np.float64)])
        self._q = np.concatenate([np.zeros(m), [self.slack_weight]])
        self._solver = osqp.OSQP()
        self._solver.setup(
            p_mat,
            self._q,
            a_mat,
            self._l,
            self._u,
            verbose=False,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            polishing=polish,
            warm_starting=True,
        )

    def solve(self, u0: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, float, str, int]:
        """Solve for one environment: ``a (K, m)``, ``b (K,)`` with ``K ≤ capacity``.

        Returns:
            ``(u, s, status, iterations)``; ``u`` may hold NaN when OSQP failed.
        """
        k = a.shape[0]
        if k > self.capacity:
            raise InvalidInputError(f"OsqpQP: {k} constraints exceed the capacity {self.capacity}")
        cap, m = self.capacity, self.m
        ax = self._ax
        blk = ax[: m * (cap + 1)].reshape(m, cap + 1)
        blk[:, :k] = a.T
        blk[:, k:cap] = 0.0
        self._l[:k] = np.where(np.isfinite(b), b, -_OSQP_INF)
        self._l[k:cap] = -_OSQP_INF
        self._q[:m] = -self.weights * u0
        self._solver.update(q=self._q, l=self._l, Ax=ax)
        res = self._solver.solve(raise_error=False)
        z = np.asarray(res.x, dtype=np.float64)
        status = str(res.info.status)
        iters = int(res.info.iter)
        if z.shape != (m + 1,):
            return np.full(m, np.nan), np.nan, status, iters
        return z[:m].copy(), float(z[m]), status, iters


class OsqpBatch:
    """The OSQP solve path over ``N`` environments: one warm-started :class:`OsqpQP` each.

    Where OSQP fails (iteration limit, numerical trouble) the exact solver
    answers for 1–2 controls, and the backup action (infeasible) otherwise.

    Args:
        weights: Diagonal of ``P``.
        lower: Control box, lower ends.
        upper: Control box, upper ends.
        backup: Backup action (inside the box).
        slack_weight: Linear slack weight ``ρ``.
        eps: OSQP ``eps_abs = eps_rel``.
        max_iter: OSQP iteration limit per solve.
        polish: OSQP solution polishing.
        exact_tol: Feasibility tolerance: a slack above ``1000·exact_tol`` is infeasible.
    """

    def __init__(
        self,
        weights: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        backup: FloatArray,
        *,
        slack_weight: float,
        eps: float,
        max_iter: int,
        polish: bool,
        exact_tol: float,
    ) -> None:
        self._weights, self._lo, self._hi, self._backup = weights, lower, upper, backup
        self._slack_weight, self._eps, self._max_iter, self._polish = slack_weight, eps, max_iter, polish
        self._exact_tol = exact_tol
        self.problems: dict[int, OsqpQP] = {}
        """The problem of each environment index, kept for warm starts."""

    def solve(
        self, u0: FloatArray, an: FloatArray, bn: FloatArray, const: FloatArray
    ) -> tuple[FloatArray, np.ndarray, np.ndarray]:
        """``(u (N, m), feasible (N,), iterations (N,))`` for normalised rows ``an (N, K, m)``, ``bn (N, K)``.

        ``const > 0`` marks an environment with a violated row the input cannot
        change (see :func:`normalise_rows`): never feasible.
        """
        n_env, k, m = an.shape
        u = np.empty((n_env, m))
        feasible = np.zeros(n_env, dtype=bool)
        iters = np.zeros(n_env, dtype=np.int64)
        for e in range(n_env):
            qp = self.problems.get(e)
            if qp is None or qp.capacity < k:
                qp = OsqpQP(
                    self._weights,
                    self._lo,
                    self._hi,
                    capacity=max(k, 16),
                    slack_weight=self._slack_weight,
                    eps_abs=self._eps,
                    eps_rel=self._eps,
                    max_iter=self._max_iter,
                    polish=self._polish,
                )
                self.problems[e] = qp
            ue, s, status, it = qp.solve(u0[e], an[e], bn[e])
            iters[e] = it
            if status.startswith("solved") and np.isfinite(ue).all() and math.isfinite(s):
                u[e] = np.clip(ue, self._lo, self._hi)
                feasible[e] = s <= 1e3 * self._exact_tol and const[e] <= 0
            elif m <= 2:
                # OSQP failed (iteration limit, numerical trouble): the exact answer is the fallback.
                sol = solve_exact(u0[e : e + 1], an[e : e + 1], bn[e : e + 1], self._weights, self._lo, self._hi)
                u[e] = sol.u[0]
                feasible[e] = bool(sol.feasible[0]) and const[e] <= 0
            else:
                u[e] = self._backup
                feasible[e] = False
        return u, feasible, iters
