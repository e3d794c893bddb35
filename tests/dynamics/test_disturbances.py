"""Wind, parameter error and the lumped disturbance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from resdob.core import InvalidInputError, xdot
from resdob.dynamics import (
    PAPER_WIND_RATE_RAD_S,
    PLANTS,
    ROBOTS,
    CarNominal,
    F110Nominal,
    ModelError,
    PointNominal,
    Wind,
    lumped_disturbance,
)

NOMINALS = {"point": PointNominal(), "car": CarNominal(), "f110": F110Nominal()}


def test_paper_wind_presets() -> None:
    point, car = Wind.paper("point"), Wind.paper("car")
    assert point.magnitude == 0.25 and car.magnitude == 2.5
    assert point.rate_rad_s == pytest.approx(2 * math.pi * 5) == PAPER_WIND_RATE_RAD_S
    with pytest.raises(InvalidInputError, match="f110"):
        Wind.paper("f110")


@given(
    magnitude=st.floats(0.0, 10.0),
    rate=st.floats(-50.0, 50.0),
    phase=st.floats(-4.0, 4.0),
    t_ns=st.integers(0, 10**12),
)
def test_wind_has_fixed_magnitude_and_turns_at_its_rate(magnitude, rate, phase, t_ns) -> None:
    wind = Wind(magnitude, rate, phase)
    a = wind.acceleration_W(t_ns)
    assert a.shape == (2,)
    assert np.linalg.norm(a) == pytest.approx(magnitude, abs=1e-9)
    if magnitude > 0.1:
        dt_ns = 1_000_000
        b = wind.acceleration_W(t_ns + dt_ns)
        turned = math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)
        assert turned == pytest.approx(rate * 1e-3, abs=1e-6)


def test_wind_direction_at_zero_and_validation() -> None:
    np.testing.assert_allclose(Wind(2.0, 1.0, math.pi / 2).acceleration_W(0), [0.0, 2.0], atol=1e-12)
    assert Wind(2.5, 10.0).jerk_bound == pytest.approx(25.0)
    for bad in ({"magnitude": -1.0}, {"rate_rad_s": math.nan}, {"phase_rad": math.inf}):
        with pytest.raises(InvalidInputError):
            Wind(**{"magnitude": 1.0, "rate_rad_s": 1.0, **bad})


@pytest.mark.parametrize("robot", ROBOTS)
def test_model_error_is_exactly_fraction_and_seeded(robot: str) -> None:
    nominal = NOMINALS[robot]
    off = ModelError(0.5, seed=3).apply(nominal)
    assert type(off) is type(nominal)
    for name in nominal.identified_params:
        ratio = getattr(off, name) / getattr(nominal, name)
        assert ratio == pytest.approx(0.5) or ratio == pytest.approx(1.5)
    assert ModelError(0.5, seed=3).apply(nominal) == off
    variants = {ModelError(0.5, seed=s).apply(nominal) for s in range(20)}
    assert len(variants) > 1, "different seeds give different errors"
    if robot == "f110":
        assert off.steer_max == nominal.steer_max, "only identified parameters are perturbed"


def test_model_error_uniform_and_validation() -> None:
    nominal = PointNominal()
    for seed in range(10):
        off = ModelError(0.3, seed=seed, uniform=True).apply(nominal)
        for name in nominal.identified_params:
            assert 0.7 - 1e-12 <= getattr(off, name) / getattr(nominal, name) <= 1.3 + 1e-12
    assert ModelError(0.0).apply(nominal) == nominal
    for bad in (-0.1, 1.0, math.nan):
        with pytest.raises(InvalidInputError):
            ModelError(bad)
    with pytest.raises(InvalidInputError):
        ModelError(0.5).apply(object())


@pytest.mark.parametrize("robot", ROBOTS)
def test_lumped_disturbance_is_truth_minus_nominal(robot: str) -> None:
    nominal = NOMINALS[robot]
    plant = PLANTS[robot](wind=Wind(1.5, 2.0, 0.3))
    u = np.array([0.7, 0.2])
    for _ in range(25):
        plant.step(u, 20_000_000)
    d = lumped_disturbance(nominal, plant, u)
    assert d.shape == (6,) and np.all(np.isfinite(d))
    np.testing.assert_allclose(d, plant.state_derivative(u) - xdot(nominal, plant.state, u), atol=1e-12)
    # The kinematic rows of f̂ ignore v_y, so d's position rows are exactly R_WB·[0, v_y].
    x = plant.state
    np.testing.assert_allclose(d[:2], [-math.sin(x[2]) * x[4], math.cos(x[2]) * x[4]], atol=1e-9)


@pytest.mark.parametrize("robot", ROBOTS)
def test_wind_enters_lumped_disturbance_as_body_frame_acceleration(robot: str) -> None:
    """Same state, with and without wind: d differs by exactly R_WBᵀ·a_W in the velocity rows."""
    u = np.array([0.5, 0.1])
    wind = Wind(2.0, 1.0, 0.7)
    calm, windy = PLANTS[robot](), PLANTS[robot](wind=wind)
    x0 = np.array([0.1, 0.2, 0.9, 0.4, 0.02, 0.3])
    calm.reset(x0, t_ns=123_456_789)
    windy.reset(x0, t_ns=123_456_789)
    nominal = NOMINALS[robot]
    delta = lumped_disturbance(nominal, windy, u) - lumped_disturbance(nominal, calm, u)
    a = wind.acceleration_W(123_456_789)
    c, s = math.cos(0.9), math.sin(0.9)
    np.testing.assert_allclose(delta, [0, 0, 0, c * a[0] + s * a[1], -s * a[0] + c * a[1], 0], atol=1e-9)


def test_lumped_disturbance_rejects_bad_control() -> None:
    with pytest.raises(InvalidInputError, match=r"PointNominal.*control"):
        lumped_disturbance(PointNominal(), PLANTS["point"](), np.array([np.nan, 0.0]))


def test_lumped_disturbance_of_a_batch_plant() -> None:
    from resdob.dynamics import BatchPlant

    batch = BatchPlant("car", 3, wind=Wind(2.5, 31.4))
    single = PLANTS["car"](wind=Wind(2.5, 31.4))
    u = np.array([0.6, 0.9])
    for _ in range(5):
        batch.step(u, 20_000_000)
        single.step(u, 20_000_000)
    d = lumped_disturbance(NOMINALS["car"], batch, u)
    assert d.shape == (3, 6)
    np.testing.assert_allclose(d, np.tile(lumped_disturbance(NOMINALS["car"], single, u), (3, 1)), atol=1e-9)


def test_seeded_wind_phase() -> None:
    a, b, c = Wind.seeded(2.5, 31.4, 1), Wind.seeded(2.5, 31.4, 1), Wind.seeded(2.5, 31.4, 2)
    assert a == b and a != c
    assert 0.0 <= a.phase_rad < 2 * math.pi and a.magnitude == 2.5
