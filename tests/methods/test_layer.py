"""The one builder: each method's observer, residual and filter from the real packages, and the
shared options' validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from resdob.core import METHOD_NAMES, Circle, InvalidInputError, SafetyContext
from resdob.core.checks import check_safety_filter
from resdob.dynamics import F110Nominal, PointNominal
from resdob.estimation import LaggedInputObserver
from resdob.learning import ResidualConfig
from resdob.methods import METHODS, SafetyOptions, build_safety_layer, default_residual_config, method_spec
from resdob.safety import pack_specs
from tests.learning.toy_env import one_thread

MODEL = PointNominal()


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    one_thread()


@pytest.mark.parametrize("name", METHOD_NAMES)
def test_layer_parts_match_the_preset(name):
    spec = method_spec(name)
    layer = build_safety_layer(name, model=MODEL, robot_radius=0.1, period_s=0.02)
    assert (layer.filter is not None) == spec.filter
    assert (layer.observer is not None) == spec.observer
    assert (layer.residual is not None) == spec.residual
    if layer.filter is None:
        return
    cfg = layer.filter.config  # type: ignore[attr-defined]
    assert (cfg.use_dob, cfg.use_residual) == (spec.observer, spec.residual)
    assert cfg.alphas == SafetyOptions().alphas and cfg.gamma_cap == SafetyOptions().gamma_cap
    assert layer.filter.residual is layer.residual  # type: ignore[attr-defined]
    assert layer.filter.robust == spec.observer  # type: ignore[attr-defined]
    if layer.residual is not None:
        assert layer.residual.config == default_residual_config()
    if layer.observer is not None:
        assert layer.observer.residual is layer.residual  # type: ignore[attr-defined]
        assert np.isfinite(layer.observer.nominal_bound)  # type: ignore[attr-defined]
        assert layer.observer.mask.tolist() == [True] * 4 + [False] * 2  # type: ignore[attr-defined]
        assert layer.dob_channels == (0, 1, 2, 3)
    ctxs = [SafetyContext(), SafetyContext(specs=(Circle((0.5, 0.0), 0.2),))]
    states = [np.zeros(6), np.array([0.1, 0.0, 0.0, 0.5, 0.0, 0.0])]
    check_safety_filter(layer.filter, MODEL, ctxs, states)


def test_observer_period_is_steps_of_the_given_control_period():
    opts = SafetyOptions(dob_period_steps=3)
    sim = build_safety_layer("dob-cbf", model=MODEL, robot_radius=0.1, period_s=0.02, options=opts)
    car = build_safety_layer("dob-cbf", model=F110Nominal(), robot_radius=0.2, period_s=0.01, options=opts)
    assert sim.observer.period_ns == 60_000_000  # type: ignore[union-attr]
    assert car.observer.period_ns == 30_000_000  # type: ignore[union-attr]


def test_packed_and_per_env_specs_give_the_same_batch():
    """What the training loop passes (packed once) and what replay passes (contexts) agree."""
    layer = build_safety_layer("res-dob-cbf", model=MODEL, robot_radius=0.1, period_s=0.02)
    assert layer.filter is not None
    ctxs = [SafetyContext(specs=(Circle((0.5, 0.0), 0.2),))] * 2
    x = np.array([[0.1, 0.0, 0.0, 0.5, 0.0, 0.0], [0.0, 0.1, 0.3, 0.8, 0.0, 0.0]])
    u = np.array([[1.0, 0.0], [1.0, 0.2]])
    a = layer.filter.filter_batch(x, u, pack_specs(ctxs))
    b = layer.filter.filter_batch(x, u, ctxs)
    np.testing.assert_array_equal(a.u, b.u)
    assert a.intervention.shape == (2,) and a.feasible.shape == (2,)


def test_residual_settings_are_the_callers():
    res = dataclasses.replace(default_residual_config(), seed=5, hidden=(8,))
    layer = build_safety_layer("res-cbf", model=MODEL, robot_radius=0.1, period_s=0.02, residual=res)
    assert layer.residual is not None and layer.residual.config == res


def test_every_method_has_a_spec_in_the_papers_order():
    assert tuple(METHODS) == METHOD_NAMES
    assert all(METHODS[n].name == n and METHODS[n].description for n in METHOD_NAMES)


def test_a_given_gamma_reaches_the_observer_and_the_default_keeps_gamma_of_t():
    default = build_safety_layer("dob-cbf", model=MODEL, robot_radius=0.1, period_s=0.02)
    assert default.observer.nominal_bound == pytest.approx(0.358, abs=5e-4)  # type: ignore[union-attr]
    opts = SafetyOptions(dob_gamma=31.7)
    for name in ("dob-cbf", "res-dob-cbf"):
        layer = build_safety_layer(name, model=MODEL, robot_radius=0.1, period_s=0.02, options=opts)
        assert layer.observer.nominal_bound == pytest.approx(31.7)  # type: ignore[union-attr]
    with pytest.raises(InvalidInputError, match="dob_gamma"):
        SafetyOptions(dob_gamma=-0.1)
    with pytest.raises(InvalidInputError, match="dob_gamma"):
        SafetyOptions(dob_gamma=float("inf"))


def test_bad_options_and_arguments_are_rejected():
    with pytest.raises(InvalidInputError):
        SafetyOptions(alphas=())
    with pytest.raises(InvalidInputError):
        SafetyOptions(dob_theta=-1.0)
    with pytest.raises(InvalidInputError):
        SafetyOptions(dob_period_steps=0)
    with pytest.raises(InvalidInputError, match="outside the 6-state model"):
        build_safety_layer(
            "dob-cbf", model=MODEL, robot_radius=0.1, period_s=0.02, options=SafetyOptions(dob_channels=(7,))
        )
    with pytest.raises(InvalidInputError, match="period_s"):
        build_safety_layer("cbf", model=MODEL, robot_radius=0.1, period_s=0.0)
    with pytest.raises(InvalidInputError, match="unknown method"):
        build_safety_layer("sac", model=MODEL, robot_radius=0.1, period_s=0.02)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="ResidualConfig"):
        ResidualConfig(lr=0.0)


def test_an_input_lag_puts_u_bar_in_the_dob_methods_estimates_only():
    opts = SafetyOptions(dob_input_lag_s=(0.05, 0.2))
    for name in METHODS:
        layer = build_safety_layer(name, model=MODEL, robot_radius=0.1, period_s=0.02, options=opts)
        if not METHODS[name].observer:
            assert layer.observer is None
            continue
        assert isinstance(layer.observer, LaggedInputObserver)
        assert layer.filter is not None and layer.filter.observer is layer.observer
        layer.observer.reset(0, np.zeros(6))
        est = layer.observer.update(20_000_000, np.zeros(6), np.array([1.0, 1.0]))
        np.testing.assert_allclose(est.input_gain, 1 - np.exp(-0.02 / np.array([0.05, 0.2])))
        np.testing.assert_allclose(est.input_state, est.input_gain)
        assert layer.observer.inner.nominal_bound == pytest.approx(0.358, abs=5e-4)  # the bound is unchanged
    one = build_safety_layer(
        "dob-cbf", model=MODEL, robot_radius=0.1, period_s=0.02, options=SafetyOptions(dob_input_lag_s=(0.05,))
    )
    assert isinstance(one.observer, LaggedInputObserver)
    np.testing.assert_array_equal(one.observer.lag.taus(2), [0.05, 0.05])


def test_bad_input_lags_are_rejected():
    for bad in ((), (0.0,), (-0.05, 0.2), (float("nan"),)):
        with pytest.raises(InvalidInputError, match="dob_input_lag_s"):
            SafetyOptions(dob_input_lag_s=bad)
    with pytest.raises(InvalidInputError, match="dob_period_steps = 1"):
        SafetyOptions(dob_input_lag_s=(0.05,), dob_period_steps=2)
    with pytest.raises(InvalidInputError, match="1 or 2 values"):
        build_safety_layer(
            "dob-cbf",
            model=MODEL,
            robot_radius=0.1,
            period_s=0.02,
            options=SafetyOptions(dob_input_lag_s=(0.05, 0.1, 0.2)),
        )


def test_row_bounds_reach_the_estimate_on_the_estimated_rows_only():
    opts = SafetyOptions(dob_row_gamma=(0.02, 0.02, 0.8, 4.6))
    layer = build_safety_layer("res-dob-cbf", model=MODEL, robot_radius=0.1, period_s=0.02, options=opts)
    assert layer.observer is not None
    np.testing.assert_array_equal(layer.observer.estimate.row_bound, [0.02, 0.02, 0.8, 4.6, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="dob_row_gamma"):
        SafetyOptions(dob_row_gamma=(0.1, 0.1))  # 4 estimated rows
    with pytest.raises(InvalidInputError, match="dob_row_gamma"):
        SafetyOptions(dob_row_gamma=(0.1, 0.1, -0.1, 1.0))
    with pytest.raises(InvalidInputError, match="dob_row_gamma"):
        SafetyOptions(dob_channels=(2, 3), dob_row_gamma=(0.1, float("inf")))


def test_the_measured_class_writes_out_the_robots_lag_and_row_bounds():
    from resdob.dynamics import CarNominal, ModelError
    from resdob.methods import MEASURED_CLASSES, resolved_options, robot_of

    opts = SafetyOptions(disturbance_class="measured")
    for model, robot in ((MODEL, "point"), (ModelError(0.5, 0).apply(CarNominal()), "car"), (F110Nominal(), "f110")):
        assert robot_of(model) == robot
        mc = MEASURED_CLASSES[robot]
        layer = build_safety_layer("dob-cbf", model=model, robot_radius=0.1, period_s=0.02, options=opts)
        assert isinstance(layer.observer, LaggedInputObserver) and layer.input_lag is not None
        assert layer.input_lag.tau_s == mc.input_lag_s
        est = layer.observer.estimate
        np.testing.assert_array_equal(est.row_bound[:4], mc.row_gamma)
        assert layer.observer.inner.inner.nominal_bound == pytest.approx(mc.gamma)  # type: ignore[attr-defined]
        assert build_safety_layer("cbf", model=model, robot_radius=0.1, period_s=0.02, options=opts).observer is None
    # explicit fields win over the table
    mine = resolved_options(SafetyOptions(disturbance_class="measured", dob_row_gamma=(1.0, 1.0, 1.0, 1.0)), "point")
    assert mine.dob_row_gamma == (1.0, 1.0, 1.0, 1.0) and mine.dob_input_lag_s == MEASURED_CLASSES["point"].input_lag_s
    assert resolved_options(SafetyOptions(), "point") == SafetyOptions()  # declared: untouched
    with pytest.raises(InvalidInputError, match="dob_a"):
        SafetyOptions(disturbance_class="measured", dob_a=2.0)  # measured for a = 1 only
    with pytest.raises(InvalidInputError, match="disturbance_class"):
        SafetyOptions(disturbance_class="guessed")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="no measured disturbance class"):
        resolved_options(opts, "drone")
