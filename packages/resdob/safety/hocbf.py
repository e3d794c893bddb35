"""High-order CBF constraints: relative degree, analytic rows, symbolic builder.

With ``ψ_0 = h`` and ``ψ_i = ψ̇_{i−1} + α_i ψ_{i−1}`` (linear class-K ``α_i``),
where ``ψ̇`` is taken along the drift ``F = f̂ + Δf (+ d̂)`` (the input does not
reach ``ψ_0 … ψ_{m−2}``: that is what relative degree ``m`` means), the robust
constraint of the paper is

    ∂ψ_{m−1}/∂x · (F + G·u) + ∂ψ_{m−1}/∂t + α_m ψ_{m−1} − ‖∂ψ_{m−1}/∂x‖·γ ≥ 0,
    G = ĝ + Δg.

This module returns it as a row ``a·u ≥ b`` with ``a = ∂ψ_{m−1}/∂x · G`` and
``b = ‖∂ψ_{m−1}/∂x‖·γ − c``, ``c = ∂ψ_{m−1}/∂x·F + ∂ψ_{m−1}/∂t + α_m ψ_{m−1}``.

* :func:`analytic_rows` computes ``a``, ``c`` and ``‖∂ψ_{m−1}/∂x‖`` for ``m ∈ {1, 2}``
  in closed form from the model's analytic ``jac_f`` and the barrier's position
  gradient/Hessian, vectorised over environments and obstacles (the hot path).
* :class:`SymbolicHOCBF` builds the chain for any ``m`` with Drake symbolic
  differentiation (used for ``m > 2``, by the verifier, and to cross-check the
  analytic rows in tests).
* :func:`detect_relative_degree` finds ``m`` from the model's structure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from resdob.core import (
    Circle,
    ControlAffineModel,
    FloatArray,
    HalfPlane,
    InvalidInputError,
    MovingCircle,
    SafetySpec,
)
from resdob.safety.barriers import BarrierTerms, circle_barrier, half_plane_barrier

__all__ = [
    "OutputTerms",
    "Rows",
    "SymbolicHOCBF",
    "analytic_rows",
    "detect_relative_degree",
    "expand_alphas",
    "output_terms",
]


def expand_alphas(alphas: Sequence[float], order: int) -> tuple[float, ...]:
    """The first ``order`` class-K gains, repeating the last one given."""
    if not alphas:
        raise InvalidInputError("alphas must not be empty")
    out = list(alphas[:order])
    while len(out) < order:
        out.append(alphas[-1])
    return tuple(float(a) for a in out)


def detect_relative_degree(
    model: ControlAffineModel,
    position_indices: tuple[int, int] = (0, 1),
    *,
    samples: int = 8,
    seed: int = 0,
    max_degree: int | None = None,
    extra_indices: tuple[int, ...] = (),
) -> int:
    """Relative degree of a position barrier ``h(p)`` under ``model``.

    Structural: ``L_f^j h`` depends on the states ``D_j`` reached from the
    position entries by ``j`` hops of the drift's dependency graph
    (``∂f_i/∂x_k ≠ 0``); the relative degree is ``1 + min{j : D_j ∩ actuated ≠ ∅}``,
    where "actuated" are the rows of ``g`` that are non-zero. The sparsity is
    the union over ``samples`` random states, so an accidental zero at one state
    (e.g. ``v = 0``) does not change the answer. ``extra_indices`` are further
    states the barrier reads (the heading, for a look-ahead point).

    Raises:
        InvalidInputError: When no input ever reaches the position.
    """
    n = model.state_dim
    rng = np.random.default_rng(seed)
    xs = rng.normal(scale=0.8, size=(samples, n)) + 0.3
    jf = np.abs(np.asarray(model.jac_f(xs), dtype=np.float64)).max(axis=0) > 0
    act = np.abs(np.asarray(model.g(xs), dtype=np.float64)).max(axis=(0, 2)) > 0
    reach = np.zeros(n, dtype=bool)
    reach[list(position_indices) + list(extra_indices)] = True
    limit = max_degree if max_degree is not None else n
    for j in range(limit):
        if np.any(reach & act):
            return j + 1
        reach = reach | jf[reach].any(axis=0)
    raise InvalidInputError(
        f"{model.name}: the control never reaches the position entries {position_indices} "
        f"within relative degree {limit}; no CBF can act on it"
    )


@dataclass(frozen=True)
class Rows:
    """HOCBF rows for ``N`` environments × ``K`` specs.

    Attributes:
        a: ``∂ψ_{m−1}/∂x · G``, shape ``(N, K, m_u)``.
        c: ``∂ψ_{m−1}/∂x·F + ∂ψ_{m−1}/∂t + α_m ψ_{m−1}``, shape ``(N, K)``.
        grad_norm: ``‖∂ψ_{m−1}/∂x‖₂``, shape ``(N, K)`` (multiplies ``γ``).
        psi_last: ``ψ_{m−1}``, shape ``(N, K)``.
        grad: ``∂ψ_{m−1}/∂x``, shape ``(N, K, n)``, when asked for (per-row disturbance bounds).
    """

    a: FloatArray
    c: FloatArray
    grad_norm: FloatArray
    psi_last: FloatArray
    grad: FloatArray | None = None


@dataclass(frozen=True)
class OutputTerms:
    """The barrier's "position" ``y(x)`` and its derivatives along the drift, batched.

    ``y`` is the robot position, or the look-ahead point ``p + l·(cos θ, sin θ)``
    when ``lookahead = l > 0`` (which puts the heading, and so the input of a
    unicycle, one derivative closer: relative degree 1).

    Attributes:
        y: ``(N, 2)``.
        y_dot: ``∂y/∂x · F_chain``, ``(N, 2)``.
        basis: Rows ``∂y/∂x`` (2 rows) and, for relative degree 2, ``∂ẏ/∂x`` with
            ``ẏ = ∂y/∂x · F_chain`` (2 more rows): ``(N, 2 or 4, n)``. Every
            ``∂ψ_{m−1}/∂x`` is a combination of these rows.
    """

    y: FloatArray
    y_dot: FloatArray
    basis: FloatArray


def output_terms(
    x: FloatArray,
    f_chain: FloatArray,
    jf_chain: FloatArray | None,
    pidx: tuple[int, int],
    heading_index: int,
    lookahead: float,
) -> OutputTerms:
    """Compute :class:`OutputTerms` for states ``x (N, n)`` (``jf_chain`` only for degree 2)."""
    n_env, n = x.shape
    i0, i1 = pidx
    rows = 2 if jf_chain is None else 4
    basis = np.zeros((n_env, rows, n))
    basis[:, 0, i0] = 1.0
    basis[:, 1, i1] = 1.0
    sel: slice | tuple[int, int] = slice(i0, i0 + 2) if i1 == i0 + 1 else (i0, i1)
    y = x[:, sel]
    y_dot = f_chain[:, sel]
    if jf_chain is not None:
        basis[:, 2:4, :] = jf_chain[:, sel, :]
    if lookahead != 0.0:
        th = x[:, heading_index]
        lc, ls = lookahead * np.cos(th), lookahead * np.sin(th)
        y = y + np.stack([lc, ls], axis=1)
        basis[:, 0, heading_index] -= ls
        basis[:, 1, heading_index] += lc
        fth = f_chain[:, heading_index]
        y_dot = y_dot + np.stack([-ls * fth, lc * fth], axis=1)
        if jf_chain is not None:
            basis[:, 2, :] -= ls[:, None] * jf_chain[:, heading_index, :]
            basis[:, 3, :] += lc[:, None] * jf_chain[:, heading_index, :]
            basis[:, 2, heading_index] -= lc * fth
            basis[:, 3, heading_index] -= ls * fth
    return OutputTerms(y, y_dot, basis)


def analytic_rows(
    order: int,
    alphas: tuple[float, ...],
    out: OutputTerms,
    bt: BarrierTerms,
    f_last: FloatArray,
    g_last: FloatArray,
    *,
    with_grad: bool = False,
) -> Rows:
    """Closed-form HOCBF rows for relative degree 1 or 2 (batched over ``N × K``).

    ``∂ψ_{m−1}/∂x = Σ_i q_i · basis_i`` with per-spec coefficients ``q``:
    ``q = n`` for ``m = 1``; for ``m = 2``, with ``r = ẏ − v_o`` and
    ``H = (I − n nᵀ)/d``: ``ψ_1 = n·r + α_1 h``, ``q = (H r + α_1 n, n)`` and
    ``∂ψ_1/∂t = −v_o·H r − α_1 n·v_o``. Then ``a = q·(basis·G)``,
    ``c = q·(basis·F) + ∂ψ/∂t + α_m ψ_{m−1}``, ``‖∂ψ/∂x‖² = qᵀ(basis·basisᵀ)q``,
    so nothing of size ``N × K × n`` is ever formed.

    Args:
        order: Relative degree ``m`` (1 or 2).
        alphas: Class-K gains ``α_1 … α_m``.
        out: The barrier's position output and its drift derivatives.
        bt: From :func:`resdob.safety.barriers.barrier_terms` at ``out.y``.
        f_last: Drift at the last level (``F_chain``, plus ``d̂`` if ``d̂`` is applied
            only there), ``(N, n)``.
        g_last: ``ĝ + Δg``, ``(N, n, m_u)``.
        with_grad: Also return ``∂ψ_{m−1}/∂x`` itself (``(N, K, n)``; off on the hot path).
    """
    nx, ny, h = bt.nx, bt.ny, bt.h
    basis = out.basis
    n_env, k = h.shape
    if order == 1:
        qm = np.empty((n_env, k, 2))
        qm[..., 0] = nx
        qm[..., 1] = ny
        c = alphas[0] * h - (nx * bt.vx + ny * bt.vy)
        psi = h
    elif order == 2:
        if basis.shape[1] != 4:
            raise InvalidInputError("analytic_rows: relative degree 2 needs the drift Jacobian")
        a1, a2 = alphas[0], alphas[1]
        rx = out.y_dot[:, 0:1] - bt.vx
        ry = out.y_dot[:, 1:2] - bt.vy
        nr = nx * rx + ny * ry
        psi = nr + a1 * h
        hrx = (rx - nx * nr) * bt.inv_d
        hry = (ry - ny * nr) * bt.inv_d
        qm = np.empty((n_env, k, 4))
        q0 = np.add(hrx, a1 * nx, out=qm[..., 0])
        q1 = np.add(hry, a1 * ny, out=qm[..., 1])
        qm[..., 2] = nx
        qm[..., 3] = ny
        # ∂ψ_1/∂t = −v_o·(H r + α_1 n) = −v_o·(q_0, q_1).
        c = a2 * psi - (bt.vx * q0 + bt.vy * q1)
    else:
        raise InvalidInputError(f"analytic_rows: relative degree {order} needs the symbolic path")
    # Per-environment projections of the basis (tiny: (N, r, 1 + m), (N, r, r)).
    fg = np.concatenate([f_last[:, :, None], g_last], axis=2)  # (N, n, 1 + m)
    proj = np.matmul(qm, np.matmul(basis, fg))  # (N, K, 1 + m): q·(B F) and q·(B G)
    c = c + proj[..., 0]
    a = proj[..., 1:]
    gram = np.matmul(basis, basis.transpose(0, 2, 1))
    norm = np.sqrt(np.maximum(np.einsum("nki,nki->nk", np.matmul(qm, gram), qm), 0.0))
    return Rows(a, c, norm, psi, np.matmul(qm, basis) if with_grad else None)


class SymbolicHOCBF:
    """The HOCBF chain of one spec kind for any relative degree, in Drake symbolic.

    The chain is built once per kind with the spec's numbers as symbolic
    parameters, so one object serves every obstacle of that kind. The drift
    inside the chain is ``f̂(x) + c`` with ``c`` a constant vector (the residual
    evaluated at the current state plus ``d̂``), matching :func:`analytic_rows`.

    Attributes:
        x: State variables, shape ``(n,)``.
        t: Time variable (seconds since the context's time).
        offset: Variables of the constant drift term ``c``, shape ``(n,)``.
        params: Spec parameters: circle ``(cx, cy, vx, vy, r)``, plane ``(nx, ny, offset)``.
        psi: ``ψ_0 … ψ_{m−1}`` as expressions.
        grad_last: ``∂ψ_{m−1}/∂x``, shape ``(n,)``.
        dt_last: ``∂ψ_{m−1}/∂t``.
    """

    def __init__(
        self,
        model: ControlAffineModel,
        kind: str,
        order: int,
        alphas: Sequence[float],
        robot_radius: float,
        position_indices: tuple[int, int] = (0, 1),
        *,
        heading_index: int = 2,
        lookahead: float = 0.0,
    ) -> None:
        with np.errstate(all="ignore"):  # numpy's float checks misfire on object arrays
            self._build(model, kind, order, alphas, robot_radius, position_indices, heading_index, lookahead)

    def _build(
        self,
        model: ControlAffineModel,
        kind: str,
        order: int,
        alphas: Sequence[float],
        robot_radius: float,
        position_indices: tuple[int, int],
        heading_index: int,
        lookahead: float,
    ) -> None:
        from pydrake.symbolic import Jacobian, MakeVectorContinuousVariable, Variable

        if kind not in ("circle", "plane"):
            raise InvalidInputError(f"SymbolicHOCBF: kind must be 'circle' or 'plane', got {kind!r}")
        if order < 1:
            raise InvalidInputError("SymbolicHOCBF: order must be ≥ 1")
        n = model.state_dim
        self.kind = kind
        self.order = order
        self.alphas = expand_alphas(alphas, order)
        self.robot_radius = float(robot_radius)
        self.position_indices = position_indices
        # pydrake's stub types this ndarray[object, ...]: the models' f/g take any scalar type.
        self.x: np.ndarray = cast(np.ndarray, MakeVectorContinuousVariable(n, "x"))
        self.t = Variable("t")
        self.offset = MakeVectorContinuousVariable(n, "c")
        i0, i1 = position_indices
        p = (self.x[i0], self.x[i1])
        if lookahead != 0.0:
            th = self.x[heading_index]
            p = (p[0] + lookahead * np.cos(th), p[1] + lookahead * np.sin(th))
        if kind == "circle":
            self.params = MakeVectorContinuousVariable(5, "s")
            cx, cy, vx, vy, r = self.params
            h = circle_barrier(p, (cx + vx * self.t, cy + vy * self.t), r, self.robot_radius)
        else:
            self.params = MakeVectorContinuousVariable(3, "s")
            nx, ny, off = self.params
            h = half_plane_barrier(p, (nx, ny), off, self.robot_radius)
        drift = np.asarray(model.f(self.x)) + self.offset
        psi = [h]
        for i in range(1, order):
            prev = psi[-1]
            grad = Jacobian(np.array([prev], dtype=object), self.x)[0]
            psi.append(grad.dot(drift) + prev.Differentiate(self.t) + self.alphas[i - 1] * prev)
        self.psi = tuple(psi)
        self.grad_last = Jacobian(np.array([psi[-1]], dtype=object), self.x)[0]
        self.dt_last = psi[-1].Differentiate(self.t)
        self._outputs = np.array([*self.psi, *self.grad_last, self.dt_last], dtype=object).reshape(-1, 1)

    def spec_params(self, spec: SafetySpec) -> tuple[float, ...]:
        """The numbers of ``spec`` in the order of :attr:`params`."""
        if self.kind == "circle" and isinstance(spec, Circle | MovingCircle):
            v = spec.velocity if isinstance(spec, MovingCircle) else (0.0, 0.0)
            return (spec.center[0], spec.center[1], v[0], v[1], spec.radius)
        if self.kind == "plane" and isinstance(spec, HalfPlane):
            return (spec.normal[0], spec.normal[1], spec.offset)
        raise InvalidInputError(f"SymbolicHOCBF({self.kind}): wrong spec {spec!r}")

    def evaluate(
        self, x: FloatArray, spec: SafetySpec, offset: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, float]:
        """``(ψ_0 … ψ_{m−1}), ∂ψ_{m−1}/∂x, ∂ψ_{m−1}/∂t`` at state ``x``, time 0."""
        from pydrake.symbolic import Evaluate

        n = len(self.x)
        off = np.zeros(n) if offset is None else np.asarray(offset, dtype=np.float64)
        env: dict[Any, float] = {self.t: 0.0}
        for var, val in zip(self.x, np.asarray(x, dtype=np.float64)):
            env[var] = float(val)
        for var, val in zip(self.offset, off):
            env[var] = float(val)
        for var, val in zip(self.params, self.spec_params(spec)):
            env[var] = float(val)
        out = np.asarray(Evaluate(self._outputs, env), dtype=np.float64).reshape(-1)
        m = self.order
        return out[:m], out[m : m + n], float(out[m + n])

    def row(
        self,
        x: FloatArray,
        spec: SafetySpec,
        f_last: FloatArray,
        g_last: FloatArray,
        offset: FloatArray | None = None,
    ) -> tuple[FloatArray, float, float, float]:
        """``(a, c, ‖∂ψ_{m−1}/∂x‖, ψ_{m−1})`` as in :class:`Rows`, for one state and spec."""
        psi, grad, dt = self.evaluate(x, spec, offset)
        a = grad @ np.asarray(g_last, dtype=np.float64)
        c = float(grad @ np.asarray(f_last, dtype=np.float64) + dt + self.alphas[-1] * psi[-1])
        return a, c, float(np.linalg.norm(grad)), float(psi[-1])
