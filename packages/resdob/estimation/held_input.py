"""A disturbance class for a held (zero-order-hold) control, with the jump at control changes.

The lumped disturbance the observer estimates is ``d = ẋ − F(x) − G(x)·u``
(``F = f̂ + Δf``, ``G = ĝ + Δg``). On the robots here the true ``ẋ`` does not
react to a new command at once (the actuators lag), so when the held command
changes from ``u⁻`` to ``u`` at a control instant, ``d`` jumps by exactly
``−G(x)·(u − u⁻)``. No Lipschitz bound on ``ḋ`` covers that, which is why the
baseline's ``γ(T)`` fails on every command change of an RL policy.

This module states the class the other way round. Write
``d_s(t) = ẋ(t) − F(x) − G(x)·u⁻`` for the disturbance *under the command
the observer's data was taken with*; it is continuous across the change. With
the observer's period equal to the control period the estimate in use on
``[t_k, t_{k+1})`` is ``d̂ = e^{−aT}·d̄`` with ``d̄`` the interval average of
``d_s`` over ``[t_{k−1}, t_k]`` (the trapezoid's quadrature error included), so

    d̂ − d(t) = e^{−aT}·(d̄ − d_s(t)) − (1 − e^{−aT})·d_s(t) + G(x)·(u − u⁻)

and, with Euclidean norms on the estimated rows (no ``√n``: the triangle
inequality holds for vectors),

    ‖d̂ − d(t)‖ ≤ e^{−aT}·Λ + (1 − e^{−aT})·θ + J,

``Λ`` bounding the lag error ``‖d̄ − d_s(t)‖`` (the smooth part, ≤ 1.5·T·sup‖ḋ_s‖
for an interval average), ``θ`` bounding ``‖d_s‖`` and ``J`` bounding the jump
``‖P·G(x)·Δu‖`` over the control box (``P`` the estimated rows).
:func:`input_jump_bound` computes ``J`` from the model; ``Λ`` and ``θ`` come
from the plant (resdob.verification.disturbance_class measures them with a
stated margin).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from resdob.core import ControlAffineModel, FloatArray, InvalidInputError, ResidualModel, option

__all__ = ["HeldInputClass", "input_jump_bound"]


@dataclass(frozen=True)
class HeldInputClass:
    """The disturbance class of a zero-order-hold loop, on the estimated rows (Euclidean norms).

    Attributes:
        theta: Bound on ``‖d_s‖``, the disturbance under the command the data was taken with.
        lag: Bound ``Λ`` on ``‖d̄ − d_s(t)‖``: the last interval's average against the value
            at any time of the next hold (quadrature error included).
        jump: Bound ``J`` on ``‖P·G(x)·Δu‖`` for a command change inside the control box.
    """

    theta: float = option(help="bound on ‖d_s‖ over the estimated rows")
    lag: float = option(help="bound Λ on the lag error ‖d̄ − d_s(t)‖ over one hold")
    jump: float = option(help="bound J on the jump ‖P·G(x)·Δu‖ at a command change")

    def __post_init__(self) -> None:
        for name in ("theta", "lag", "jump"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InvalidInputError(f"HeldInputClass: {name} must be a finite number ≥ 0, got {v!r}")

    def gamma(self, a: float, T: float) -> float:
        """``e^{−aT}·Λ + (1 − e^{−aT})·θ + J``: the error bound for ``t ≥ T`` (observer period = control period)."""
        if not (math.isfinite(a) and a > 0 and math.isfinite(T) and T > 0):
            raise InvalidInputError(f"HeldInputClass.gamma: need finite a > 0 and T > 0, got a={a!r}, T={T!r}")
        e = math.exp(-a * T)
        return e * self.lag + (1.0 - e) * self.theta + self.jump


def input_jump_bound(
    model: ControlAffineModel,
    channels: Sequence[int],
    states: FloatArray,
    residual: ResidualModel | None = None,
) -> float:
    """``max ‖P·G(x)·Δu‖`` over ``states`` and every ``Δu`` between two points of the control box.

    ``‖P·G(x)·Δu‖`` is convex in ``Δu`` for a fixed ``x``, so its maximum over the
    box of differences ``[lo − hi, hi − lo]`` is at a vertex; it is convex in ``x``
    too wherever ``G`` is affine in ``x`` (the three nominal models: constant, or
    linear in ``v_x``), so passing the vertices of the state envelope gives the
    maximum over the whole envelope. With a residual, ``G = ĝ + Δg`` is not affine
    and the value is a maximum over the given states only (a measurement).

    Args:
        model: The nominal model the filter and observer believe.
        channels: The estimated state rows ``P``.
        states: ``(K, n)`` states of the envelope (its vertices for an affine ``ĝ``).
        residual: The residual whose ``Δg`` the observer's predictor adds, if any.
    """
    x = np.atleast_2d(np.asarray(states, dtype=np.float64))
    if x.ndim != 2 or x.shape[1] != model.state_dim or not np.all(np.isfinite(x)):
        raise InvalidInputError(f"input_jump_bound: states must be finite, shape (K, {model.state_dim})")
    rows = list(channels)
    if not rows or any(not 0 <= c < model.state_dim for c in rows):
        raise InvalidInputError(f"input_jump_bound: channels {tuple(channels)} outside the model's states")
    g = np.asarray(model.g(x), dtype=np.float64).reshape(x.shape[0], model.state_dim, model.control_dim)
    if residual is not None:
        g = g + np.asarray(residual.delta_g(x), dtype=np.float64).reshape(g.shape)
    width = model.control_bounds.upper_array - model.control_bounds.lower_array
    vertices = np.array(list(itertools.product((-1.0, 1.0), repeat=model.control_dim))) * width
    jumps = np.einsum("kij,vj->kvi", g[:, rows, :], vertices)
    return float(np.max(np.linalg.norm(jumps, axis=2)))
