"""HOCBF construction: relative degree, analytic rows vs symbolic, Lie derivatives along the flow."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd

from resdob.core import (
    Circle,
    ControlAffineModel,
    DisturbanceEstimate,
    HalfPlane,
    InvalidInputError,
    MovingCircle,
    SafetyContext,
    SafetySpec,
)
from resdob.safety import CBFFilter, FilterConfig, SymbolicHOCBF, barrier, detect_relative_degree, method_preset
from tests.safety.helpers import ConstantResidual, TripleIntegrator

R = 0.12
SPECS: tuple[SafetySpec, ...] = (
    Circle((1.2, 0.4), 0.3),
    MovingCircle((-0.8, 1.0), (0.3, -0.2), 0.25),
    HalfPlane((0.0, -1.0), -2.0),
)
X = np.array([0.1, 0.2, 0.7, 0.6, 0.05, 0.3])
D_HAT = np.array([0.02, -0.03, 0.1, 0.2, -0.1, 0.05])
RESIDUAL = ConstantResidual(
    c=(0.01, -0.02, 0.05, -0.1, 0.0, 0.0),
    d=((0.0, 0.0), (0.0, 0.0), (0.0, 0.1), (0.2, 0.0), (0.0, 0.0), (0.0, 0.0)),
)


def test_relative_degree_detected_for_real_models(any_model: ControlAffineModel) -> None:
    assert detect_relative_degree(any_model) == 2
    # A look-ahead point reads the heading, which the input reaches directly.
    assert detect_relative_degree(any_model, extra_indices=(2,)) == 1
    assert CBFFilter(any_model, robot_radius=R, config=method_preset("cbf")).relative_degree == 2
    cfg = method_preset("cbf", lookahead=0.1)
    assert CBFFilter(any_model, robot_radius=R, config=cfg).relative_degree == 1


def test_relative_degree_three_and_unreachable() -> None:
    assert detect_relative_degree(TripleIntegrator()) == 3
    with pytest.raises(InvalidInputError):
        detect_relative_degree(TripleIntegrator(), position_indices=(0, 1), max_degree=2)


def _filter(model: ControlAffineModel, lookahead: float, chain: bool = True) -> CBFFilter:
    cfg = method_preset("res-dob-cbf", lookahead=lookahead, disturbance_in_chain=chain, alphas=(1.5, 2.5))
    return CBFFilter(model, robot_radius=R, residual=RESIDUAL, robust=False, config=cfg)


@pytest.mark.parametrize("lookahead", [0.0, 0.1])
@pytest.mark.parametrize("chain", [True, False])
def test_analytic_rows_match_symbolic_chain(any_model: ControlAffineModel, lookahead: float, chain: bool) -> None:
    flt = _filter(any_model, lookahead, chain)
    ctx = SafetyContext(SPECS, disturbance=DisturbanceEstimate(0, D_HAT, 0.0))
    cs = flt.constraints(X, ctx)
    m = flt.relative_degree
    assert m == (1 if lookahead else 2)
    f_last = any_model.f(X) + RESIDUAL.delta_f(X) + D_HAT
    g_last = any_model.g(X) + RESIDUAL.delta_g(X)
    offset = RESIDUAL.delta_f(X) + (D_HAT if chain else 0.0)
    for k, spec in enumerate(SPECS):
        kind = "plane" if isinstance(spec, HalfPlane) else "circle"
        sym = SymbolicHOCBF(any_model, kind, m, (1.5, 2.5), R, lookahead=lookahead)
        a, c, norm, psi = sym.row(X, spec, f_last, g_last, offset)
        np.testing.assert_allclose(cs.a[0, k], a, atol=1e-10, err_msg=f"a, spec {k}")
        np.testing.assert_allclose(cs.b[0, k], -c, atol=1e-10, err_msg=f"b, spec {k}")
        assert cs.grad_norm[0, k] == pytest.approx(norm, abs=1e-10)
        assert cs.psi_last[0, k] == pytest.approx(psi, abs=1e-10)
        assert cs.barriers[0, k] == pytest.approx(
            barrier(spec, X, robot_radius=R) if lookahead == 0 else sym.evaluate(X, spec, offset)[0][0],
            abs=1e-12,
        )


def _psi1(model: ControlAffineModel, spec: SafetySpec, x: np.ndarray, t: float, offset: np.ndarray, a1: float) -> float:
    """ψ_1 = dh/ds along the chain drift + α_1 h, by AutoDiff in s (independent of the filter's algebra)."""
    s = AutoDiffXd(0.0, np.array([1.0]))
    drift = np.asarray(model.f(x)) + offset
    xs = np.array([x[i] + s * drift[i] for i in range(len(x))], dtype=object)
    h = barrier(spec, xs, t + s, robot_radius=R)
    return float(h.derivatives()[0]) + a1 * float(h.value())


@pytest.mark.parametrize("k", range(len(SPECS)))
def test_degree_two_row_is_the_time_derivative_along_the_flow(any_model: ControlAffineModel, k: int) -> None:
    """a·u + c equals dψ_1/dt + α_2 ψ_1 along ẋ = F + G·u (central differences of an AutoDiff ψ_1)."""
    flt = _filter(any_model, 0.0)
    spec = SPECS[k]
    ctx = SafetyContext(SPECS, disturbance=DisturbanceEstimate(0, D_HAT, 0.0))
    cs = flt.constraints(X, ctx)
    u = np.array([0.3, -0.4])
    offset = RESIDUAL.delta_f(X) + D_HAT
    xdot = any_model.f(X) + RESIDUAL.delta_f(X) + D_HAT + (any_model.g(X) + RESIDUAL.delta_g(X)) @ u
    eps = 1e-6
    # The chain freezes Δf and d̂ at the current state: keep the offset fixed along the flow.
    dpsi = (
        _psi1(any_model, spec, X + eps * xdot, eps, offset, 1.5)
        - _psi1(any_model, spec, X - eps * xdot, -eps, offset, 1.5)
    ) / (2 * eps)
    psi1 = _psi1(any_model, spec, X, 0.0, offset, 1.5)
    assert cs.psi_last[0, k] == pytest.approx(psi1, abs=1e-10)
    lhs = cs.a[0, k] @ u - cs.b[0, k]
    assert lhs == pytest.approx(dpsi + 2.5 * psi1, abs=1e-6)


def test_robust_margin_is_gamma_times_gradient_norm(any_model: ControlAffineModel) -> None:
    flt = CBFFilter(any_model, robot_radius=R, config=method_preset("dob-cbf"))
    rows = []
    for gamma in (0.0, 0.1, 0.5):
        ctx = SafetyContext(SPECS, disturbance=DisturbanceEstimate(0, D_HAT, gamma))
        rows.append(flt.constraints(X, ctx))
    for cs, gamma in zip(rows, (0.0, 0.1, 0.5)):
        np.testing.assert_allclose(cs.b - rows[0].b, gamma * rows[0].grad_norm, atol=1e-12)
    assert np.all(rows[0].grad_norm > 0)
    # robust=False ignores γ.
    plain = CBFFilter(any_model, robot_radius=R, robust=False, config=method_preset("dob-cbf"))
    cs = plain.constraints(X, SafetyContext(SPECS, disturbance=DisturbanceEstimate(0, D_HAT, 0.5)))
    np.testing.assert_allclose(cs.b, rows[0].b, atol=1e-12)


def test_relative_degree_three_uses_the_symbolic_chain_and_holds() -> None:
    model = TripleIntegrator()
    cfg = method_preset("cbf", alphas=(2.0, 2.0, 2.0))
    flt = CBFFilter(model, robot_radius=0.1, config=cfg)
    assert flt.relative_degree == 3
    x = np.array([0.0, 0.0, 0.3, 0.0, 0.0, 0.0])  # heading for the wall at x = 1
    ctx = SafetyContext((HalfPlane((-1.0, 0.0), -1.0), Circle((0.0, 2.0), 0.3)))
    res = flt.filter(x, np.array([5.0, 0.0]), ctx)
    cs = flt.constraints(x, ctx)
    assert res.feasible and res.intervened
    assert np.all(cs.a[0] @ res.u >= cs.b[0] - 1e-7)
    # Wall: h = 1 − x − r, ψ_1 = −v + 2h, ψ_2 = −a − 2v + 2ψ_1 = 2.4, and
    # ψ̇_2 + 2ψ_2 = −j − 4a − 4v + 2ψ_2 ≥ 0 caps the jerk at 3.6.
    h = 1.0 - 0.0 - 0.1
    psi1 = -0.3 + 2 * h
    psi2 = -0.0 - 2 * 0.3 + 2 * psi1
    assert cs.psi_last[0, 0] == pytest.approx(psi2)
    np.testing.assert_allclose(res.u, [3.6, 0.0], atol=1e-9)
    # The rows are a·u ≥ b with a = ∂ψ_2/∂x·g = (−1, 0).
    np.testing.assert_allclose(cs.a[0, 0], [-1.0, 0.0], atol=1e-12)


def test_config_validation() -> None:
    for bad in (
        {"alphas": ()},
        {"alphas": (1.0, -1.0)},
        {"weights": (0.0, 1.0)},
        {"slack_weight": 0.0},
        {"position_indices": (0, 0)},
        {"lookahead": -0.1},
        {"gamma_cap": -1.0},
    ):
        with pytest.raises(InvalidInputError):
            FilterConfig(**bad)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError):
        method_preset("nope")
