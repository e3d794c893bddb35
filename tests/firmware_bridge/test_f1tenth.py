"""F1TENTH conversion constants and inverses."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from resdob.core import InvalidInputError
from resdob.firmware_bridge import (
    STEER_MAX_RAD,
    STEER_MIN_RAD,
    erpm_to_speed,
    servo_to_steering,
    speed_to_erpm,
    steering_to_servo,
)


def test_constants_from_the_f1tenth_stack() -> None:
    assert speed_to_erpm(1.0) == 4614
    assert speed_to_erpm(-2.0) == -9228
    assert steering_to_servo(0.0) == pytest.approx(0.5304)
    assert steering_to_servo(0.1) == pytest.approx(-0.12135 + 0.5304)
    assert steering_to_servo(10.0) == 0.15
    assert steering_to_servo(-10.0) == 0.85
    assert pytest.approx((0.85 - 0.5304) / -1.2135) == STEER_MIN_RAD
    assert pytest.approx((0.15 - 0.5304) / -1.2135) == STEER_MAX_RAD
    assert STEER_MIN_RAD < 0 < STEER_MAX_RAD


@given(st.floats(-5.0, 5.0))
def test_speed_round_trip(v: float) -> None:
    assert abs(erpm_to_speed(speed_to_erpm(v)) - v) <= 0.5 / 4614 + 1e-12


@given(st.floats(STEER_MIN_RAD, STEER_MAX_RAD))
def test_steering_round_trip_inside_clamp(d: float) -> None:
    assert servo_to_steering(steering_to_servo(d)) == pytest.approx(d, abs=1e-12)


@given(st.floats(-3.0, 3.0))
def test_servo_always_clamped(d: float) -> None:
    assert 0.15 <= steering_to_servo(d) <= 0.85


@pytest.mark.parametrize("fn", [speed_to_erpm, erpm_to_speed, steering_to_servo, servo_to_steering])
def test_non_finite_rejected(fn) -> None:
    with pytest.raises(InvalidInputError):
        fn(math.nan)
