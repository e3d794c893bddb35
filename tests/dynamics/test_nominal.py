"""Nominal models: equations, Jacobians, scalar types, batches, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.autodiffutils import ExtractGradient, ExtractValue, InitializeAutoDiff
from pydrake.symbolic import Evaluate, Jacobian, MakeVectorContinuousVariable

from resdob.core import ControlAffineModel, InvalidInputError, xdot
from resdob.core.checks import check_model
from resdob.dynamics import STATE_NAMES, STEER_LIMIT_RAD, CarNominal, F110Nominal, PointNominal

MODELS = [
    PointNominal(),
    CarNominal(),
    F110Nominal(),
    PointNominal(k_v1=1.3, k_v2=0.7, k_omega=4.0),
    CarNominal(k_v1=2.0, k_v2=0.3, k_omega=1.1),
    F110Nominal(k_v1=0.8, k_v2=5.0, k_omega=2.0),
]
IDS = [repr(m) for m in MODELS]


@pytest.mark.parametrize("model", MODELS, ids=IDS)
def test_conformance_all_scalar_types(model: ControlAffineModel) -> None:
    assert isinstance(model, ControlAffineModel)
    check_model(model, samples=5, scalar_types=("float", "autodiff", "symbolic"))
    assert model.state_names == STATE_NAMES
    assert model.angle_indices == (2,)


def _rand_xu(model, seed: int):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=6)
    u = rng.uniform(model.control_bounds.lower_array, model.control_bounds.upper_array)
    return x, u


def test_point_equations() -> None:
    m = PointNominal(k_v1=1.3, k_v2=0.7, k_omega=4.0)
    x, u = _rand_xu(m, 1)
    th, vx = x[2], x[3]
    expected = [vx * math.cos(th), vx * math.sin(th), 4.0 * u[1], 0.7 * (1.3 * u[0] - vx), 0.0, 0.0]
    np.testing.assert_allclose(xdot(m, x, u), expected, atol=1e-12)


def test_car_equations() -> None:
    m = CarNominal(k_v1=2.0, k_v2=0.3, k_omega=1.1)
    x, u = _rand_xu(m, 2)
    th, vx = x[2], x[3]
    c_l, c_r = u
    expected = [vx * math.cos(th), vx * math.sin(th), 1.1 * (c_r - c_l), 2.0 * (0.3 * (c_l + c_r) - vx), 0.0, 0.0]
    np.testing.assert_allclose(xdot(m, x, u), expected, atol=1e-12)


def test_f110_equations_and_steering_map() -> None:
    m = F110Nominal(k_v1=0.8, k_v2=5.0, k_omega=2.0)
    x, u = _rand_xu(m, 3)
    th, vx = x[2], x[3]
    expected = [vx * math.cos(th), vx * math.sin(th), 2.0 * vx * u[1], 5.0 * (0.8 * u[0] - vx), 0.0, 0.0]
    np.testing.assert_allclose(xdot(m, x, u), expected, atol=1e-12)
    s_max = m.control_bounds.upper_array[1]
    assert s_max == pytest.approx(math.tan(STEER_LIMIT_RAD))
    assert F110Nominal.steering_angle(s_max) == pytest.approx(STEER_LIMIT_RAD)
    assert F110Nominal.steering_input(0.2) == pytest.approx(math.tan(0.2))


@pytest.mark.parametrize("model", MODELS[:3], ids=IDS[:3])
def test_batch_equals_single_for_autodiff(model) -> None:
    rng = np.random.default_rng(4)
    xs = rng.normal(size=(3, 6))
    xa = InitializeAutoDiff(xs.reshape(-1)).reshape(3, 6)
    fa, ga, jfa, jga = model.f(xa), model.g(xa), model.jac_f(xa), model.jac_g(xa)
    assert fa.shape == (3, 6) and ga.shape == (3, 6, 2) and jfa.shape == (3, 6, 6) and jga.shape == (3, 6, 2, 6)
    for k in range(3):
        np.testing.assert_allclose(ExtractValue(fa[k]).reshape(-1), model.f(xs[k]), atol=1e-12)
        np.testing.assert_allclose(ExtractValue(ga[k]), model.g(xs[k]), atol=1e-12)
        np.testing.assert_allclose(ExtractValue(jga[k].reshape(12, 6)).reshape(6, 2, 6), model.jac_g(xs[k]), atol=1e-12)
        # d f(x_k) / d x_k sits in the k-th 6-column block of the 18 derivatives.
        grad = ExtractGradient(fa[k])[:, 6 * k : 6 * k + 6]
        np.testing.assert_allclose(grad, model.jac_f(xs[k]), atol=1e-12)


@pytest.mark.parametrize("model", MODELS[:3], ids=IDS[:3])
def test_symbolic_jacobians_match_analytic(model) -> None:
    xs = MakeVectorContinuousVariable(6, "x")
    x0 = np.random.default_rng(5).normal(size=6)
    env = {xs[i]: float(x0[i]) for i in range(6)}
    jac_sym = Evaluate(Jacobian(model.f(xs), xs), env)
    np.testing.assert_allclose(jac_sym, model.jac_f(x0), atol=1e-12)
    jf_sym = np.asarray(model.jac_f(xs))
    np.testing.assert_allclose(Evaluate(jf_sym, env), model.jac_f(x0), atol=1e-12)
    g_sym = np.asarray(model.g(xs))
    for j in range(2):
        np.testing.assert_allclose(
            Evaluate(Jacobian(g_sym[:, j], xs), env), model.jac_g(x0)[:, j, :], atol=1e-12, err_msg=f"column {j}"
        )


@pytest.mark.parametrize("model", MODELS[:3], ids=IDS[:3])
def test_bad_input_errors_name_model_and_shape(model) -> None:
    with pytest.raises(InvalidInputError, match=rf"{model.name}.*\(6,\) or \(N, 6\).*\(5,\)"):
        model.f(np.zeros(5))
    with pytest.raises(InvalidInputError, match=rf"{model.name}.*\(6,\) or \(N, 6\).*\(2, 3\)"):
        model.g(np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match=rf"{model.name}.*non-finite"):
        model.jac_f(np.array([0, 0, np.nan, 0, 0, 0.0]))
    with pytest.raises(InvalidInputError, match=model.name):
        model.jac_g(np.full((4, 6), np.inf))


@pytest.mark.parametrize("cls", [PointNominal, CarNominal, F110Nominal])
@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_parameters_must_be_positive(cls, bad) -> None:
    for name in ("k_v1", "k_v2", "k_omega"):
        with pytest.raises(InvalidInputError, match=name):
            cls(**{name: bad})


def test_f110_bounds_validation() -> None:
    with pytest.raises(InvalidInputError):
        F110Nominal(v_cmd_min=2.0, v_cmd_max=1.0)
    with pytest.raises(InvalidInputError):
        F110Nominal(steer_max=2.0)


def test_models_are_frozen_and_hashable() -> None:
    m = PointNominal()
    with pytest.raises(AttributeError):
        m.k_v1 = 2.0  # type: ignore[misc]
    assert hash(m) == hash(PointNominal())
    assert m.params() == {"k_v1": m.k_v1, "k_v2": m.k_v2, "k_omega": m.k_omega}


@pytest.mark.parametrize("model", MODELS[:3], ids=IDS[:3])
def test_symbolic_batch_evaluates_to_the_float_batch(model) -> None:
    from pydrake.symbolic import MakeMatrixContinuousVariable

    xs = MakeMatrixContinuousVariable(3, 6, "x")
    x0 = np.random.default_rng(6).normal(size=(3, 6))
    env = {xs[i, j]: float(x0[i, j]) for i in range(3) for j in range(6)}
    np.testing.assert_allclose(Evaluate(model.f(xs), env), model.f(x0), atol=1e-12)
    np.testing.assert_allclose(Evaluate(model.g(xs).reshape(18, 2), env).reshape(3, 6, 2), model.g(x0), atol=1e-12)
    jf = Evaluate(model.jac_f(xs).reshape(18, 6), env).reshape(3, 6, 6)
    np.testing.assert_allclose(jf, model.jac_f(x0), atol=1e-12)
    jg = Evaluate(model.jac_g(xs).reshape(36, 6), env).reshape(3, 6, 2, 6)
    np.testing.assert_allclose(jg, model.jac_g(x0), atol=1e-12)
